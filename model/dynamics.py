"""Equations of motion by automatic differentiation of the Lagrangian, the motor and the drives -> one CasADi Function.

``build_model(scene)`` returns a :class:`Model` whose ``ode(x, u, p) -> xdot`` is the scene's dynamics and whose
``output(x, u, p) -> y`` gives the measurable signals. Parameters that do not change the mode shapes are the inputs
``p`` (see ``PARAM_NAMES``), so every scene sharing a model structure shares one built Function (cached). The payload
and the root spring change the mode shapes, so each of their values is a structure of its own; a model built on
another scene's modes (``build_model(scene, basis=other)``, a Ritz basis) takes them as inputs too, so that scenes
differing in them (a robust slew's samples) share one Function.

State layout (spec §8): ``[theta, q_1..q_N, theta_dot, q_1_dot..q_N_dot, current]`` where applicable:
theta [rad], q_i [-] (v = l Σ φ_i q_i), theta_dot [rad/s], q_i_dot [1/s], current [A].
A rigid arm keeps ``[theta, theta_dot(, current)]``; a prescribed hub angle keeps ``[q, q_dot]``.
Inputs: voltage [V] | torque [N m] | (theta [rad], theta_dot [rad/s], theta_ddot [rad/s^2]) by drive kind.

The mechanics come in two exact forms (``FORMS``): the quadrature Lagrangian of ``model.lagrangian`` (the reference,
every level) and the polynomial modal form of ``model.modal_form`` (LIN0, LIN, NL4); ``form="auto"`` takes the
cheaper one for the structure (``model.modal_form.preferred_form``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import motor
from .errors import SceneError
from .lagrangian import EndConditions, quadrature_mechanics
from .modal import hub_locked_omega, modal_damping
from .modal_form import POLYNOMIAL_LEVELS, modal_mechanics, preferred_form
from .modes import ModeSet, mode_set, quadrature_tables
from .scene import Payload, Scene

PARAM_NAMES = ("EI", "hub_inertia", "R_a", "L_a", "K_m", "K_b", "B", "gear_ratio", "efficiency", "damping",
               "payload_mass", "payload_inertia", "K_e")
"""Names of the parameter vector p, in order; units N m^2, kg m^2, ohm, H, N m/A, V s/rad, N m s/rad, -, -, -,
kg, kg m^2, - (K_e: 0 for a clamped root). The last three act only in a model on another scene's modes
(``build_model(..., basis=)``); elsewhere they shape the modes and are constants of the structure."""

FORMS = ("auto", "modal", "quadrature", "single-rule")

OUTPUT_UNITS = {"tip_deflection": "m", "tip_shortening": "m", "current": "A", "voltage": "V", "torque": "N m",
                "energy": "J", "angular_momentum": "kg m^2/s", "vibration_energy": "J", "max_slope_sq": "-"}


def parameter_vector(scene: Scene) -> np.ndarray:
    """The parameter vector p (shape (len(PARAM_NAMES),)) of a scene."""
    m = scene.motor
    return np.array([scene.arm.EI, scene.hub.inertia, m.R_a, m.L_a, m.K_m, m.K_b, m.B, m.gear_ratio,
                     m.efficiency, scene.model.damping, scene.payload.mass, scene.payload.inertia,
                     0.0 if scene.root.clamped else scene.root.K_e], dtype=float)


def structure_key(scene: Scene) -> Scene:
    """The scene with every parameter of ``p`` set to a canonical value: scenes with equal keys share Functions."""
    return dataclasses.replace(
        scene, name="structure", arm=dataclasses.replace(scene.arm, EI=1.0),
        hub=dataclasses.replace(scene.hub, mass=0.0, extra_inertia=0.0),
        motor=type(scene.motor)(L_a=1.0), limits=type(scene.limits)(),
        model=dataclasses.replace(scene.model, damping=0.0))


def _basis_key(scene: Scene, rotary: bool) -> Scene:
    """``structure_key`` with the payload and a spring root's K_e canonical too: the structure of a model on
    another scene's modes (``rotary``: with the payload's rotary inertia term, whose NL4 form is not polynomial)."""
    key = structure_key(scene)
    return dataclasses.replace(key, payload=Payload(inertia=1.0 if rotary else 0.0),
                               root=dataclasses.replace(key.root, K_e=key.root.K_e if key.root.clamped else 1.0))


def _mode_parameters(scene: Scene) -> tuple[float, float, float]:
    """(K_e, a2, a3) of the scene's hub-locked modes (``model.modes.mode_set``)."""
    arm, pay = scene.arm, scene.payload
    return scene.root.K_e, pay.mass / arm.mass, pay.inertia / (arm.mass * arm.length**2)


@dataclass(frozen=True)
class Model:
    """The dynamics of one scene as CasADi Functions, plus names and the scene's nominal parameters.

    ode(x[nx], u[nu], p[np]) -> xdot[nx];  output(x[nx], u[nu], p[np]) -> y[ny] (``output_names``, SI units).
    """

    scene: Scene
    ode: ca.Function
    output: ca.Function
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    p: np.ndarray
    modes: ModeSet | None
    linearization: ca.Function | None   # (p) -> (M0, K0): mass and stiffness of [theta; q] at rest
    mechanics: ca.Function | None = None
    """(x, u, p) -> (M, f): the equations of motion ``ode`` solves for the accelerations, M(q) [theta_ddot; q_ddot] = f
    (M (N+1, N+1) symmetric positive definite, f (N+1,) every generalised force: motor, friction, damping, velocity
    terms, stiffness), for collocation in implicit form; None where the ode has no such rows (rigid arm, prescribed
    hub, angle drive)."""

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.input_names)

    @property
    def n_modes(self) -> int:
        return 0 if self.modes is None else self.modes.n

    def rest_state(self, theta: float = 0.0) -> np.ndarray:
        """The state of the arm at rest, undeformed, at hub angle theta [rad] (shape (nx,))."""
        x = np.zeros(self.nx)
        if "theta" in self.state_names:
            x[self.state_names.index("theta")] = theta
        return x

    def index(self, name: str) -> int:
        """Position of a state by name."""
        return self.state_names.index(name)

    def output_index(self, name: str) -> int:
        return self.output_names.index(name)


def build_model(scene: Scene, form: str = "auto", basis: Scene | None = None) -> Model:
    """The Model of a scene; Functions are built once per model structure and reused (see ``structure_key``).

    form: how the arm's mechanics are built (``FORMS``): "modal" (polynomial, LIN0/LIN/NL4 only), "quadrature"
    (the reference) or "auto" (the cheaper of the two for the structure). Both are the same equations to round-off.
    "single-rule": the quadrature form with NLX on one Gauss rule instead of its panels (the form the panels
    replaced, kept as their reference).

    basis: a scene of the same structure but for its payload and root K_e, whose hub-locked modes become the
    scene's Ritz basis (default: the scene's own modes, exact). The scene's payload mass, inertia and K_e are then
    parameters of p, so every scene on one basis shares one Function (with the payload mass and spring terms kept
    whatever their value, the payload's rotary term where the scene or the basis has a rotary inertia). On its own
    modes such a model is the exact one to round-off. A rigid arm has no modes: basis is ignored.
    """
    if form not in FORMS:
        raise SceneError("form", form, f"must be one of {FORMS}")
    level = scene.model.level
    if form == "modal" and level not in POLYNOMIAL_LEVELS:
        raise SceneError("form", form, f"the {level} level is not polynomial: use the quadrature form")
    if form == "auto":
        form = preferred_form(level, scene.model.modes)
    if basis is None or scene.model.rigid:
        structure = _build_structure(structure_key(scene), form)
    elif _basis_key(basis, False) != _basis_key(scene, False):
        raise SceneError("basis", basis.name, f"differs from scene {scene.name} in more than its payload and "
                         "root K_e (arm, hub, attachment, clamped or spring root, fidelity and drive must agree)")
    else:
        rotary = scene.payload.inertia > 0 or basis.payload.inertia > 0
        structure = _build_structure(_basis_key(scene, rotary), form, _mode_parameters(basis))
    return dataclasses.replace(structure, scene=scene, p=parameter_vector(scene))


def clear_model_cache() -> None:
    """Forget every built model structure, so that the next ``build_model`` builds its Functions again (what a
    benchmark of the build times)."""
    _build_structure.cache_clear()


@functools.lru_cache(maxsize=64)
def _build_structure(scene: Scene, form: str, basis: tuple[float, float, float] | None = None) -> Model:
    """The Functions of a structure; ``basis``: the (K_e, a2, a3) of another scene's modes, with the end
    conditions as parameters (``build_model``)."""
    fid = scene.model
    p = ca.SX.sym("p", len(PARAM_NAMES))
    P = dict(zip(PARAM_NAMES, ca.vertsplit(p)))
    if fid.rigid:
        return _rigid_model(scene, p, P)
    return _flexible_model(scene, p, P, form, basis)


def _motor_force(scene: Scene, P: dict, thd, x_i, u_in):
    """Hub torque, current, voltage and the current's derivative (None without a current state) for the drive."""
    kt = motor.torque_constant(P["K_m"], P["gear_ratio"], P["efficiency"])
    ke = motor.emf_constant(P["K_b"], P["gear_ratio"])
    kind = scene.drive.kind
    if kind == "torque":
        return u_in, ca.SX(math.nan), ca.SX(math.nan), None
    if scene.model.inductance:
        return kt * x_i, x_i, u_in, motor.current_rate(u_in, x_i, thd, P["R_a"], P["L_a"], ke)
    i = motor.resistive_current(u_in, thd, P["R_a"], ke)
    return kt * i, i, u_in, None


def _drive_io(scene: Scene):
    kind = scene.drive.kind
    if kind == "angle":
        return ("theta", "theta_dot", "theta_ddot")
    return ("voltage",) if kind == "voltage" else ("torque",)


def _has_current_state(scene: Scene) -> bool:
    return scene.drive.kind == "voltage" and scene.model.inductance


def _output_function(scene, x, u, p, signals: dict) -> tuple[ca.Function, tuple[str, ...]]:
    applies = {k: v for k, v in signals.items()
               if not (scene.drive.kind in ("torque", "angle") and k in ("current", "voltage"))}
    names = tuple(applies)
    return ca.Function("output", [x, u, p], [ca.vertcat(*applies.values())], ["x", "u", "p"], ["y"],
                       {"cse": True}), names


def _rigid_model(scene: Scene, p, P) -> Model:
    """RIGID (spec §4): J_tot theta_ddot = T_m - B theta_dot, with the motor where driven by voltage."""
    th, thd = ca.SX.sym("theta"), ca.SX.sym("theta_dot")
    has_i = _has_current_state(scene)
    i = ca.SX.sym("current") if has_i else ca.SX(0)
    u = ca.SX.sym("u", len(_drive_io(scene)))
    J = scene.inertia_total - scene.hub.inertia + P["hub_inertia"]
    Tm, cur, volt, di = _motor_force(scene, P, thd, i, u[0])
    thdd = (Tm - P["B"] * thd) / J
    x = ca.vertcat(th, thd, i) if has_i else ca.vertcat(th, thd)
    xdot = ca.vertcat(thd, thdd, di) if has_i else ca.vertcat(thd, thdd)
    names = ("theta", "theta_dot") + (("current",) if has_i else ())
    E = 0.5 * J * thd**2
    zero = ca.SX(0)
    output, out_names = _output_function(scene, x, u, p, {
        "tip_deflection": zero, "tip_shortening": zero, "current": cur, "voltage": volt, "torque": Tm,
        "energy": E, "angular_momentum": J * thd, "vibration_energy": zero, "max_slope_sq": zero})
    ode = ca.Function("ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"], {"cse": True})
    return Model(scene, ode, output, names, _drive_io(scene), out_names, np.zeros(len(PARAM_NAMES)), None, None)


def _flexible_model(scene: Scene, p, P, form: str, basis: tuple[float, float, float] | None) -> Model:
    """LIN0, LIN, NL4, NLX with two-way or prescribed-hub coupling and any drive (spec §4, §6, §8), on the scene's
    own modes or (``basis``) on the modes of (K_e, a2, a3) with the end conditions as parameters."""
    fid, arm = scene.model, scene.arm
    N = fid.modes
    modes = mode_set(N, *(basis or _mode_parameters(scene)))
    ends = (EndConditions.of_scene(scene) if basis is None else
            EndConditions(P["payload_mass"], P["payload_inertia"], P["K_e"], scene.root.clamped, has_mass=True,
                          has_inertia=scene.payload.inertia > 0))
    tab = quadrature_tables(modes)
    level = fid.level
    q, qd, thd = ca.SX.sym("q", N), ca.SX.sym("q_dot", N), ca.SX.sym("theta_dot")
    xd = ca.vertcat(thd, qd)

    # Mechanics: M(q) xdd + h(q, xd) = -dU/dx + Q; LIN0 keeps M(0) and the quadratic U of LIN.
    mechanics = modal_mechanics if form == "modal" else functools.partial(quadrature_mechanics,
                                                                          panels=form != "single-rule")
    en = mechanics(scene, tab, "LIN" if level == "LIN0" else level, q, qd, thd, P["EI"], P["hub_inertia"], ends)
    M = en.M
    zeros_q = ca.SX.zeros(N)
    M0 = ca.substitute(M, q, zeros_q)
    K0 = ca.substitute(ca.jacobian(en.grad_U, q), q, zeros_q)
    if level == "LIN0":
        M = M0
        T = 0.5 * ca.dot(xd, ca.mtimes(M0, xd))
        U = 0.5 * ca.dot(q, ca.mtimes(K0, q))
        b = ca.vertcat(0, -ca.mtimes(K0, q))
    else:
        T, U = en.T, en.U
        b = -en.h - ca.vertcat(0, en.grad_U)

    omega = hub_locked_omega(modes.P, P["EI"], arm.rho, arm.length)
    Qq = -modal_damping(P["damping"], omega, arm.mass, arm.length) * qd
    H = ca.mtimes(M[0, :], xd)                         # angular momentum = dL/d(theta_dot)
    vib = U + 0.5 * ca.dot(qd, ca.mtimes(M[1:, 1:], qd))

    kind = scene.drive.kind
    u = ca.SX.sym("u", len(_drive_io(scene)))
    has_i = _has_current_state(scene)
    i = ca.SX.sym("current") if has_i else ca.SX(0)
    th = ca.SX.sym("theta")
    if kind == "angle":
        thdd = u[2]
        qdd = _flex_rows(M, b, Qq, thdd)
        Tm = ca.mtimes(M[0, :], ca.vertcat(thdd, qdd)) - b[0] + P["B"] * thd
        x = ca.vertcat(q, qd)
        xdot = ca.vertcat(qd, qdd)
        substitute_rate = True
        names = tuple(f"q{k + 1}" for k in range(N)) + tuple(f"q{k + 1}_dot" for k in range(N))
        cur = volt = ca.SX(math.nan)
    else:
        Tm, cur, volt, di = _motor_force(scene, P, thd, i, u[0])
        Qth = Tm - P["B"] * thd
        if fid.coupling:
            forces = b + ca.vertcat(Qth, Qq)
            xdd = _solve_spd(M, forces)
            thdd, qdd = xdd[0], xdd[1:]
        else:                                           # PRESCRIBED-HUB: theta follows the rigid model
            thdd = Qth / M0[0, 0]
            qdd = _flex_rows(M, b, Qq, thdd)
        x = ca.vertcat(th, q, thd, qd, i) if has_i else ca.vertcat(th, q, thd, qd)
        xdot = ca.vertcat(thd, qd, thdd, qdd, di) if has_i else ca.vertcat(thd, qd, thdd, qdd)
        substitute_rate = False
        names = (("theta",) + tuple(f"q{k + 1}" for k in range(N)) + ("theta_dot",)
                 + tuple(f"q{k + 1}_dot" for k in range(N)) + (("current",) if has_i else ()))

    signals = {"tip_deflection": en.tip_deflection, "tip_shortening": en.tip_shortening, "current": cur,
               "voltage": volt, "torque": Tm, "energy": T + U, "angular_momentum": H,
               "vibration_energy": vib, "max_slope_sq": en.max_slope_sq}
    if substitute_rate:                                 # the hub rate is an input of the angle drive
        xdot = ca.substitute(xdot, thd, u[1])
        signals = {k: ca.substitute(v, thd, u[1]) for k, v in signals.items()}
    output, out_names = _output_function(scene, x, u, p, signals)
    # Forward-mode Jacobians (ad_weight 0): for this ode about half the instructions and time of the reverse mode
    # CasADi picks by default (NL4, 3 modes: 16,908 vs 27,641), and the stiff integrators evaluate it often.
    ode = ca.Function("ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"], {"cse": True, "ad_weight": 0})
    lin = ca.Function("linearization", [p], [M0, ca.blockcat([[ca.SX(0), ca.SX.zeros(1, N)],
                                                             [ca.SX.zeros(N, 1), K0]])], ["p"], ["M0", "K0"])
    mechanics = (ca.Function("mechanics", [x, u, p], [M, forces], ["x", "u", "p"], ["M", "f"], {"cse": True})
                 if kind != "angle" and fid.coupling else None)
    return Model(scene, ode, output, names, _drive_io(scene), out_names, np.zeros(len(PARAM_NAMES)), modes, lin,
                 mechanics)


def _solve_spd(M, b):
    """M^-1 b for the symmetric positive definite mass matrix M (N+1, N+1) of [theta; q], eliminating the q rows
    first and theta last: with LIN0's constant M_qq everything but the last pivot then folds into constants."""
    n = M.shape[0]
    order = list(range(1, n)) + [0]
    x = _ldl_solve(M[order, order], b[order])
    return ca.vertcat(*[x[order.index(k)] for k in range(n)])


def _ldl_solve(A, b):
    """A^-1 b for a symmetric positive definite SX matrix A (n, n) by LDLᵀ without pivoting (stable for SPD;
    fewer operations than casadi.solve's QR)."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        d[j] = A[j, j] - sum((L[j][k] ** 2 * d[k] for k in range(j)), ca.SX(0))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0))) / d[j]
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / d[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))
    return ca.vertcat(*x)


def _flex_rows(M, b, Qq, thdd):
    """q_ddot from the q rows with the hub acceleration given: M_qq q_ddot = b_q + Q_q - M_q,theta theta_ddot."""
    return _ldl_solve(M[1:, 1:], b[1:] + Qq - M[1:, 0] * thdd)
