"""The optimal slew of ``ocp.slew.optimal_slew`` stated in rockit: the peer of the flexarm transcription.

The same optimal control problem and the same NLP scaling as ``ocp.transcription`` (hold "linear", fixed time,
one sample):

* dynamics: the scene's own ``model.ode(x, u, p)`` (``model.dynamics.build_model``) in scaled variables
  x = S x~ (S = the scales of ``ocp.slew_setup.rigid_reference``: theta by theta_T, q_i by the rigid cycloidal
  design's peak |q_i|, theta_dot by theta_T/T, ..., current by imax) and scaled time tau = t/T in [0, 1]:
  dx~/dtau = T S^-1 ode(S x~, u_scale v~, p);
* input: the voltage v~ = V/u_scale is a STATE, dv~/dtau = K s~ with the control s~ piecewise constant on
  the K intervals, so V is piecewise linear on the grid and v~_{k+1} = v~_k + s~_k: flexarm's knot value and
  increment (the same NLP variables);
* boundary: x~(0) = 0, v~(0) = 0; theta~(1) = 1, theta_dot~(1) = 0, current~(1) = 0, v~(1) = 0;
* path: |V| <= vmax at every knot and collocation point, |i| <= imax at the knots 0..K-1 and at every
  collocation point (the knot K is fixed at i = 0);
* objective, times ``FIXED_TIME_OBJECTIVE_SCALE``: w_vib E(T)/E_ref + w_smooth sum_k s~_k^2 / h, E = the
  "vibration_energy" output [J] at T, weights ``ocp.slew.DEFAULT_WEIGHTS`` (its copper weight is 0: no term);
* rows: the collocation equations are divided by K (``set_der(..., scale=K)``), i.e. h dx~/dtau = h f as in
  flexarm; with rockit's own unit row scale (dx~/dtau = f) Ipopt stops at "acceptable" after 262
  iterations (measured once, em-Ke0.2, K = 100, Radau), so the peer would measure the row scaling only;
* initial guess: the rigid design's simulated trajectory at the knots and collocation points, clipped to the
  boundary values as flexarm clips its guess to the bounds.

Method: rockit's ``DirectCollocation(N=K, degree, scheme)``. Solvers: Ipopt (options as flexarm's: MUMPS,
tol 1e-8, max_iter 500) or fatrop through CasADi's nlpsol plugin (``structure_detection="auto"``, tol 1e-8,
max_iter 500); both with ``expand=True`` (rockit builds MX, expanded to SX for speed). In rockit 0.6.7 the
fatrop plugin rejects this layout at its structure detection (see ``scripts/bench_slew_rockit.py``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import casadi as ca
import numpy as np
import rockit

from model.dynamics import build_model
from model.scene import Scene
from ocp.collocation import IPOPT_OPTIONS, collocation_tables
from ocp.slew import DEFAULT_WEIGHTS
from ocp.slew_setup import rigid_reference
from ocp.transcription import FIXED_TIME_OBJECTIVE_SCALE, SlewRequest

SOLVERS = ("ipopt", "fatrop")


@dataclass(eq=False)
class RockitSlew:
    """A rockit statement of the slew and its last solution.

    ocp: the rockit Ocp (``solve()`` re-solves from the same initial guess); build_time_s: the rigid reference,
    the Ocp and its transcription [s] (the NLP solver itself is created by the first ``solve``); after
    ``solve``: objective (unscaled, -), u_knots (K+1,) voltage at the knots [V], vibration_energy [J] at T,
    iterations, status, solve_time_s (wall time of ``ocp.solve()``) [s].
    """

    ocp: rockit.Ocp
    solver: str
    K: int
    degree: int
    scheme: str
    build_time_s: float
    _v: ca.MX = field(repr=False)
    _obj_unscaled: ca.MX = field(repr=False)
    _energy: ca.MX = field(repr=False)
    u_scale: float = 1.0
    objective: float = math.nan
    u_knots: np.ndarray | None = None
    vibration_energy: float = math.nan
    iterations: int = -1
    status: str = ""
    solve_time_s: float = math.nan

    def solve(self) -> "RockitSlew":
        """Solve (from the stored initial guess), time the wall clock of ``ocp.solve()``, record the results."""
        start = time.perf_counter()
        sol = self.ocp.solve()
        self.solve_time_s = time.perf_counter() - start
        stats = sol.stats
        self.status = str(stats.get("return_status", "?"))
        self.iterations = int(stats.get("iter_count", -1))
        self.objective = float(sol.value(self._obj_unscaled))
        self.vibration_energy = float(sol.value(self._energy))
        self.u_knots = np.asarray(sol.sample(self._v, grid="control")[1], float).ravel() * self.u_scale
        return self


def rockit_slew(scene: Scene, theta_T: float, T: float, vmax: float, imax: float, K: int = 100,
                degree: int = 3, scheme: str = "radau", solver: str = "ipopt",
                solver_options: dict | None = None) -> RockitSlew:
    """The slew of ``theta_T`` [rad] in ``T`` [s] on ``scene`` (a voltage drive with the current state, i.e.
    inductance kept) under |V| <= vmax [V], |i| <= imax [A], on K intervals of collocation ``degree`` on
    ``scheme`` ("radau" or "legendre") points, stated in rockit and solved by ``solver`` ("ipopt" or "fatrop";
    ``solver_options`` go into the plugin's own options dict). Not solved yet: call ``.solve()``."""
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r}: must be one of {SOLVERS}")
    start = time.perf_counter()
    model = build_model(scene)
    names = model.state_names
    if scene.drive.kind != "voltage" or "current" not in names:
        raise ValueError("rockit_slew states the voltage-driven model with the current state (inductance kept)")
    tau_c = collocation_tables(degree, scheme)[0]
    mesh = SimpleNamespace(K=K, d=degree, tau=tau_c, opts=SimpleNamespace(hold="linear"))
    ref = rigid_reference((model,), SlewRequest(T, theta_T, vmax, imax), mesh)
    xs, us, iscale, E_ref = ref.scaling.xscale, ref.scaling.u_scale, ref.scaling.i_scale, ref.scaling.E_ref
    w = DEFAULT_WEIGHTS
    h = 1.0 / K
    p = ca.DM(model.p)

    ocp = rockit.Ocp(t0=0.0, T=1.0)
    x = ocp.state(model.nx)
    v = ocp.state()
    s = ocp.control()
    ocp.set_der(x, T * model.ode(xs * x, us * v, p) / xs, scale=K)
    ocp.set_der(v, K * s, scale=K)

    i_th, i_thd, i_cur = names.index("theta"), names.index("theta_dot"), names.index("current")
    ocp.subject_to(ocp.at_t0(x) == 0)
    ocp.subject_to(ocp.at_t0(v) == 0)
    ocp.subject_to(ocp.at_tf(x[i_th]) == 1)
    ocp.subject_to(ocp.at_tf(x[i_thd]) == 0)
    ocp.subject_to(ocp.at_tf(x[i_cur]) == 0)
    ocp.subject_to(ocp.at_tf(v) == 0)
    ulim, ilim = vmax / us, imax / iscale
    current = model.output(xs * x, us * v, p)[model.output_index("current")] / iscale
    ocp.subject_to(-ulim <= (v <= ulim), grid="control")
    ocp.subject_to(-ulim <= (v <= ulim), grid="integrator_roots")
    ocp.subject_to(-ilim <= (current <= ilim), grid="control", include_last=False)
    ocp.subject_to(-ilim <= (current <= ilim), grid="integrator_roots")

    energy = ocp.at_tf(model.output(xs * x, 0, p)[model.output_index("vibration_energy")])
    obj = w["vib"] * energy / E_ref + w["smooth"] * ocp.sum(s ** 2) / h
    ocp.add_objective(FIXED_TIME_OBJECTIVE_SCALE * obj)

    # initial guess: the rigid design at the knots and collocation points (flexarm's pack_guess, clipped to
    # the boundary values as flexarm clips its guess to the bounds)
    tk = np.linspace(0.0, 1.0, K + 1)
    tc = ((np.arange(K)[:, None] + tau_c[None, :]) * h).ravel()
    xk, xc = ref.xk[0].copy(), ref.xc[0].reshape(K * degree, -1)
    xk[0] = 0.0
    xk[-1, [i_th, i_thd, i_cur]] = [1.0, 0.0, 0.0]
    u = ref.u
    vk = np.clip(u, -ulim, ulim)
    vk[0] = vk[-1] = 0.0
    vc = (vk[:-1, None] + tau_c[None, :] * np.diff(vk)[:, None]).ravel()
    grid, keep = np.unique(np.r_[tk, tc], return_index=True)
    X_all, V_all = np.vstack([xk, xc])[keep], np.r_[vk, vc][keep]
    ocp.set_initial(x, ca.interpolant("x_guess", "linear", [grid], X_all.ravel())(ocp.t))
    ocp.set_initial(v, ca.interpolant("v_guess", "linear", [grid], V_all)(ocp.t))
    ocp.set_initial(s, np.diff(u))

    if solver == "ipopt":
        opts = {**IPOPT_OPTIONS, **(solver_options or {})}     # the same Ipopt settings as flexarm's
        ocp.solver("ipopt", {"print_time": False, "expand": True, "ipopt": opts})
    else:
        opts = {"print_level": 0, "tol": 1e-8, "max_iter": 500, **(solver_options or {})}
        ocp.solver("fatrop", {"print_time": False, "expand": True, "structure_detection": "auto", "fatrop": opts})
    ocp.method(rockit.DirectCollocation(N=K, degree=degree, scheme=scheme))
    ocp.transcribe()
    return RockitSlew(ocp, solver, K, degree, scheme, time.perf_counter() - start, v, obj, energy, us)
