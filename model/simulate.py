"""Forward simulation of a scene under a sampled drive signal with CasADi's SUNDIALS integrators (CVODES, IDAS).

The drive signal is piecewise linear between its samples (``hold="linear"``) or held constant from each sample
to the next (``hold="zoh"``), and held at its last value after the last sample. A repeated sample time marks a
jump. The integrator is restarted at every jump (and at the end of the signal, where it kinks), never stepping
over a discontinuity. Between restarts a linear signal is evaluated inside the right-hand side by a lookup on
its samples, so CVODES keeps its step size across the (small) kinks of a finely sampled smooth signal.

Validity: every Trajectory carries a ``model.validity.Validity``, whether the arm's slope stayed where its
model level is meaningful; ``success`` stays about the integration. ``stop_when_invalid=True`` ends the run
at the first check past the level's limit instead (50 checks over the horizon: the integrator restarts at
each), for inputs that drive a model far outside its validity, where the stiffening arm makes the
integrator crawl.
"""

from __future__ import annotations

import csv
import functools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from .compiled import compiled as compile_function, compiled_alone, compiler, is_cached
from .dynamics import Model, build_model
from .errors import InputError, SceneError, SimulationFailed
from .scene import Scene
from .validity import VALIDITY_LIMITS, Validity

DRIVE_COLUMNS = {"voltage": ("voltage",), "torque": ("torque",), "angle": ("theta", "theta_dot", "theta_ddot")}
HOLDS = ("linear", "zoh")
METHODS = ("cvodes", "adams", "idas", "rk", "collocation")
"""Integrators: CVODES with BDF (stiff; default), CVODES with Adams–Moulton (non-stiff, high order), IDAS (BDF),
and CasADi's fixed-step explicit Runge–Kutta 4 ("rk") and Radau collocation ("collocation", degree 3), whose
step is ``max_step`` (they ignore rtol and atol)."""
FIXED_STEP = ("rk", "collocation")

BREAKDOWN_SLOPE_SQ = {"LIN0": 1.0, "LIN": 1.0, "NL4": 1.0, "NLX": 1.0}
"""v_s^2 [-] at which a run has left its model far behind (the slope past 90 deg, which the series and linear
levels allow; NLX's curvature term is a barrier at 1, so there only the tip test can stop it): a run stops there by
default (``stop_when_diverged``), as it does when the tip deflection grows longer than the arm. A linear model
driven past its divergence speed (no geometric stiffening) grows exponentially there and the integrator would
follow it for minutes."""
AUTO_COMPILE_INSTRUCTIONS = 20000
"""``compiled="auto"`` compiles a right-hand side above this size (the 6-mode exact-shortening check of a 3-mode
scene: 27k instructions, 5.6 s to compile alone, then 1.1-1.8 s a verification against 6-7 s in the VM); below
it the virtual machine is as fast as a compile would pay back in one run, unless the right-hand side's library
with its Jacobian is in the cache already (a job compiled it: ``ocp.bands.compile_mode``), which then runs 3-5x
faster with the same numbers (bit for bit on every NL4 preset). Whenever the right-hand side is compiled, an output
Function above this size is compiled alone too (the 6-mode check's 24.6k instructions: 0.7 s at 8,001 output
times in the VM, 0.08 s compiled, 4.4 s once to compile; the same numbers)."""
VALIDITY_CHECKS = 50
"""Number of validity checks over the horizon with ``stop_when_invalid`` (the integrator restarts at each)."""


@dataclass(frozen=True)
class DriveSignal:
    """A sampled drive signal: times t [s] (shape (n,), non-decreasing, a repeated time is a jump) and
    values (shape (n, nu)) in the drive's units, with the hold between samples ("linear" or "zoh")."""

    t: np.ndarray
    values: np.ndarray
    hold: str = "linear"
    names: tuple[str, ...] = ("voltage",)

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        v = np.asarray(self.values, dtype=float)
        if v.ndim == 1:
            v = v[:, None]
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "values", v)
        if t.ndim != 1 or t.size < 1:
            raise InputError("drive signal: t must be a non-empty 1-D array")
        if v.shape != (t.size, len(self.names)):
            raise InputError(f"drive signal: values have shape {v.shape}, expected ({t.size}, {len(self.names)})")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise InputError("drive signal: t and values must be finite (no NaN or inf)")
        if np.any(np.diff(t) < 0):
            raise InputError("drive signal: t must be non-decreasing")
        if t.size > 2 and np.any((np.diff(t)[:-1] == 0) & (np.diff(t)[1:] == 0)):
            raise InputError("drive signal: at most two samples may share a time (a jump)")
        if self.hold not in HOLDS:
            raise InputError(f"drive signal: hold must be one of {HOLDS}, got {self.hold!r}")

    def __call__(self, t) -> np.ndarray:
        """Signal values at times t (shape (len(t), nu)); right-continuous at jumps."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.hold == "zoh":
            idx = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 1)
            return self.values[idx]
        # np.interp takes the later of two samples that share a time: right-continuous at a jump
        return np.column_stack([np.interp(t, self.t, col) for col in self.values.T])

    def breakpoints(self) -> np.ndarray:
        """Times where the integrator must restart: jumps, the last sample, and every sample of a ZOH signal."""
        if self.hold == "zoh":
            return np.unique(self.t)
        jumps = self.t[1:][np.diff(self.t) == 0]
        return np.unique(np.r_[jumps, self.t[-1]])

    def segment(self, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
        """The samples of the piece [a, b] [s] between two breakpoints, for a linear lookup that is smooth inside:
        times (k,) [s], a first, then the samples strictly inside (a, b), b last; values (k, nu) with the right
        limit at a and the left limit at b (a jump at either end belongs to the neighbouring piece)."""
        inner = (self.t > a) & (self.t < b)
        tk = np.r_[a, self.t[inner], b]
        at_b = np.flatnonzero(self.t == b)
        left_b = self.values[at_b[0]] if at_b.size else self(b)[0]
        return tk, np.vstack([self(a), self.values[inner], left_b])

    @classmethod
    def from_csv(cls, path: str | Path, drive_kind: str, hold: str = "linear") -> "DriveSignal":
        """Read a CSV with a header row: column ``t`` and the drive's columns (see DRIVE_COLUMNS)."""
        names = DRIVE_COLUMNS[drive_kind]
        try:
            with open(path, newline="") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise InputError(f"input file {path}: {exc.strerror}") from None
        if not rows:
            raise InputError(f"input file {path}: empty")
        header = [h.strip() for h in rows[0]]
        missing = [c for c in ("t",) + names if c not in header]
        if missing:
            raise InputError(f"input file {path}: missing column(s) {', '.join(missing)} for a {drive_kind} drive "
                             f"(has {', '.join(header)})")
        cols = [header.index(c) for c in ("t",) + names]
        try:
            data = np.array([[float(r[c]) for c in cols] for r in rows[1:] if r], dtype=float)
        except (ValueError, IndexError) as exc:
            raise InputError(f"input file {path}: non-numeric or missing value ({exc})") from None
        if data.size == 0:
            raise InputError(f"input file {path}: no data rows")
        return cls(data[:, 0], data[:, 1:], hold=hold, names=names)

    def to_csv(self, path: str | Path) -> None:
        """Write the samples with a header row ``t,<names>``."""
        _write_csv(path, ("t",) + self.names, np.column_stack([self.t, self.values]))


def _write_csv(path, header, data) -> None:
    """A header row, then the rows of data (n, k) with 10 significant digits ("%.10g"), CSV's CRLF line ends."""
    row = ",".join(["%.10g"] * len(header)) + "\r\n"        # 3x faster than csv.writer, the same bytes
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerow(header)
        fh.write("".join([row % tuple(r) for r in np.asarray(data, dtype=float).tolist()]))


@dataclass(frozen=True)
class Trajectory:
    """A simulation result: times t [s] (n,), states x (n, nx), outputs y (n, ny), the drive u (n, nu).

    ``success`` and ``message`` say whether the integration reached the end; ``validity`` whether the result is
    meaningful for the model level (None only for a trajectory built by hand), see ``valid`` and ``warnings``.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    state_names: tuple[str, ...]
    output_names: tuple[str, ...]
    input_names: tuple[str, ...]
    success: bool
    message: str
    stats: dict = field(default_factory=dict)
    validity: Validity | None = None

    @property
    def valid(self) -> bool:
        """False when the run left its model level's validity (see ``validity``)."""
        return self.validity is None or self.validity.valid

    @property
    def warnings(self) -> list[str]:
        """One line per problem of a run that integrated: empty, or the validity message."""
        return [] if self.valid else [self.validity.message]

    def to_dict(self) -> dict:
        """Scalars for a summary.json: success, message, valid, warnings, validity (a dict), t_end [s], the stats."""
        return {"success": self.success, "message": self.message, "valid": self.valid, "warnings": self.warnings,
                "validity": None if self.validity is None else self.validity.to_dict(),
                "t_end": float(self.t[-1]), **self.stats}

    def __getitem__(self, name: str) -> np.ndarray:
        """A signal by name: a state, an output or an input (shape (n,))."""
        for names, data in ((self.state_names, self.x), (self.output_names, self.y), (self.input_names, self.u)):
            if name in names:
                return data[:, names.index(name)]
        raise KeyError(f"no signal {name!r} (states {self.state_names}, outputs {self.output_names})")

    CSV_COLUMNS = ("t", "theta", "theta_dot", "tip_deflection", "tip_shortening", "current", "voltage", "torque",
                   "energy")

    def to_csv(self, path: str | Path) -> None:
        """Write the public columns that apply (t, theta, theta_dot, tip_deflection, tip_shortening, current,
        voltage, torque, energy), then every modal coordinate."""
        cols = [c for c in self.CSV_COLUMNS if c == "t" or self._has(c)]
        extra = [n for n in self.state_names if n not in cols]
        data = np.column_stack([self.t if c == "t" else self[c] for c in cols + extra])
        _write_csv(path, cols + extra, data)

    def _has(self, name):
        return name in self.state_names or name in self.output_names or name in self.input_names


@functools.lru_cache(maxsize=256)
def _integrator(ode: ca.Function, nu: int, grid: tuple[float, ...], method: str, lookup_n: int,
                rtol: float, atol: float, max_step: float):
    """A cached CasADi integrator over ``grid`` (t0 first). With lookup_n > 0 the drive is a linear lookup on
    lookup_n samples passed as parameters; otherwise it is a piecewise-constant control on the grid."""
    nx = ode.size1_in(0)
    np_ = ode.size1_in(2)
    x, t, p = ca.MX.sym("x", nx), ca.MX.sym("t"), ca.MX.sym("p", np_)
    if method in FIXED_STEP:
        opts = {"number_of_finite_elements": _fixed_steps(grid, max_step)}
    else:
        opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 200000}
        if max_step > 0:
            opts["max_step_size"] = max_step
    if method == "adams":
        method, opts["linear_multistep_method"] = "cvodes", "adams"
    if lookup_n > 0:
        tk, vk = ca.MX.sym("tk", lookup_n), ca.MX.sym("vk", lookup_n, nu)
        lookup = ca.interpolant("drive", "linear", [lookup_n], nu)   # parametric grid and values
        u = lookup(t, tk, ca.vec(vk.T))
        dae = {"x": x, "t": t, "p": ca.vertcat(p, tk, ca.vec(vk)), "ode": ode(x, u, p)}
    else:
        u = ca.MX.sym("u", nu)
        dae = {"x": x, "t": t, "u": u, "p": p, "ode": ode(x, u, p)}
    return ca.integrator("sim", method, dae, grid[0], list(grid[1:]), opts)


def _fixed_steps(grid: tuple[float, ...], step: float) -> int:
    """Number of fixed steps of at most ``step`` [s] over a grid (at least one per output interval)."""
    return max(len(grid) - 1, math.ceil((grid[-1] - grid[0]) / step - 1e-9))


def simulate(scene_or_model: Scene | Model, signal: DriveSignal, t_end: float, *, t_out=None,
             x0=None, p=None, rtol: float = 1e-8, atol: float = 1e-10, method: str = "cvodes",
             max_step: float = 0.0, compiled: bool | str = False, raise_on_failure: bool = False,
             stop_when_invalid: bool = False, stop_when_diverged: bool = True) -> Trajectory:
    """Integrate the scene's dynamics under ``signal`` from t = 0 to ``t_end`` [s].

    t_out: output times (default 1 ms grid); x0: initial state (default rest at theta = 0);
    p: parameter vector (default the scene's); method: one of METHODS; max_step: largest step [s] (0: none; the
    step of the fixed-step methods, required there); compiled: evaluate the right-hand side as compiled C code
    (model.compiled; the first use per model structure compiles, then it is cached): True with its compiled
    Jacobian, "ode" alone (finite-difference Jacobian, ~20x cheaper to compile), "auto" as ``auto_compiled`` says
    (a large output Function is compiled alone with a compiled right-hand side: AUTO_COMPILE_INSTRUCTIONS).
    Returns a Trajectory; on integrator failure ``success`` is False and the message says why (or
    SimulationFailed is raised with ``raise_on_failure``). The result's ``validity`` says whether the slopes
    stayed within the model level's validity (module docstring); with ``stop_when_invalid`` a run that leaves it
    stops there, with ``success`` False and the partial trajectory. ``stop_when_diverged`` (default) ends a run
    that leaves its model by a wide margin (BREAKDOWN_SLOPE_SQ, or a tip deflection longer than the arm) at the
    first output time past it, within the integration itself (the state is frozen there, so the integrator
    finishes at once): ``success`` False, the message says when and why, the trajectory is kept up to there.
    """
    scene = scene_or_model.scene if isinstance(scene_or_model, Model) else scene_or_model
    if scene.model.auto:
        raise SceneError("model.fidelity", "auto", "must be resolved for the input before simulating: "
                         "model.fidelity.resolve_fidelity(scene, signal, t_end)")
    model = scene_or_model if isinstance(scene_or_model, Model) else build_model(scene)
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    if method in FIXED_STEP and not max_step > 0:
        raise InputError(f"method {method!r} is fixed-step: give its step as max_step > 0 [s]")
    if not (np.isfinite(t_end) and t_end > 0):
        raise InputError(f"t_end must be a positive finite time, got {t_end!r}")
    if signal.values.shape[1] != model.nu:
        raise InputError(f"drive signal has {signal.values.shape[1]} column(s) {signal.names}, the "
                         f"{model.scene.drive.kind} drive needs {model.input_names}")
    t_out = np.linspace(0, t_end, int(round(t_end * 1000)) + 1) if t_out is None else np.asarray(t_out, float)
    x = model.rest_state() if x0 is None else np.asarray(x0, dtype=float).copy()
    p = model.p if p is None else np.asarray(p, dtype=float)
    level = model.scene.model.level
    guarded = _guarded(model, stop_when_diverged)
    measure = _guarded_ode(model, BREAKDOWN_SLOPE_SQ[level])[1] if guarded else None
    ode, output = _evaluated(model, guarded, compiled)
    checked = stop_when_invalid and "max_slope_sq" in model.output_names and level in VALIDITY_LIMITS
    cuts = [b for b in signal.breakpoints() if 0 < b < t_end]
    if checked:
        cuts = np.union1d(cuts, np.linspace(0.0, t_end, VALIDITY_CHECKS + 1)[1:-1])
    bounds = np.r_[0.0, cuts, t_end]
    xs, ts, start = [x[None, :]], [np.array([0.0])], time.perf_counter()
    success, message, n_steps = True, "ok", 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        inside = t_out[(t_out > a) & (t_out < b)]
        if signal.hold == "zoh":
            grid = np.unique(np.r_[a, signal.t[(signal.t > a) & (signal.t < b)], inside, b])
            F = _integrator(ode, model.nu, tuple(grid), method, 0, rtol, atol, max_step)
            u = signal(grid[:-1]).T
            args = dict(x0=x, p=p, u=u)
        else:
            grid = np.r_[a, inside, b]
            seg = signal.segment(a, b)
            F = _integrator(ode, model.nu, tuple(grid), method, seg[0].size, rtol, atol, max_step)
            args = dict(x0=x, p=np.r_[p, seg[0], seg[1].T.ravel()])
        try:
            res = F(**args)
        except RuntimeError as exc:
            success, message = False, f"integrator failed in [{a:g}, {b:g}] s: {failure_reason(exc)}"
            break
        xf = np.array(res["xf"]).T
        n_steps += _fixed_steps(tuple(grid), max_step) if method in FIXED_STEP else int(F.stats().get("nsteps", 0))
        if not np.all(np.isfinite(xf)):
            success, message = False, f"non-finite state in [{a:g}, {b:g}] s"
            break
        xs.append(xf)
        ts.append(grid[1:])
        x = xf[-1]
        if checked and not _slope_sq(model, xf, signal(grid[1:]), p).max() <= VALIDITY_LIMITS[level]:
            success, message = False, f"stopped at t = {b:.4g} s: outside {level} validity (stop_when_invalid)"
            break
    t_all, x_all = np.concatenate(ts), np.vstack(xs)
    keep = np.isin(t_all, t_out)
    t_all, x_all = t_all[keep], x_all[keep]
    u_all = signal(t_all)
    y_all = map_outputs(output, x_all, u_all, p)
    if guarded:
        broken, values = _breakdown(measure, x_all, BREAKDOWN_SLOPE_SQ[level])
        if broken.any():
            k = int(np.argmax(broken))
            t_all, x_all, u_all, y_all = t_all[:k + 1], x_all[:k + 1], u_all[:k + 1], y_all[:k + 1]
            reason = _breakdown_reason(values[k], BREAKDOWN_SLOPE_SQ[level], model.scene.arm.length)
            success, message = False, (f"stopped at t = {t_all[-1]:.4g} s: the arm left the {level} model by a "
                                       f"wide margin ({reason}); stop_when_diverged=False integrates on")
    stats = {"wall_time_s": time.perf_counter() - start, "segments": len(bounds) - 1, "nsteps": n_steps,
             "method": method, "rtol": rtol, "atol": atol}
    traj = Trajectory(t_all, x_all, y_all, u_all, model.state_names, model.output_names, model.input_names,
                      success, message, stats, Validity.of_outputs(level, t_all, y_all, model.output_names))
    if raise_on_failure and not success:
        raise SimulationFailed(message)
    return traj


def compile_ahead(model: Model, compiled: bool | str = "auto", stop_when_diverged: bool = True) -> None:
    """Compile into the cache (``model.compiled``) what ``simulate(model, ..., compiled=compiled,
    stop_when_diverged=...)`` loads, without simulating: a job that will need it starts the compiler early
    (``flexarm slew`` does so in a process of its own while it solves). Nothing to do once it is cached."""
    _evaluated(model, _guarded(model, stop_when_diverged), compiled)


def _guarded(model: Model, stop_when_diverged: bool) -> bool:
    level = model.scene.model.level
    return stop_when_diverged and level in BREAKDOWN_SLOPE_SQ and "max_slope_sq" in model.output_names


def _evaluated(model: Model, guarded: bool, compiled: bool | str) -> tuple[ca.Function, ca.Function]:
    """The right-hand side (``_guarded_ode`` when ``guarded``) and the output Function ``simulate`` evaluates for
    its ``compiled`` (compiled ones loaded, or compiled and cached first)."""
    ode = _guarded_ode(model, BREAKDOWN_SLOPE_SQ[model.scene.model.level])[0] if guarded else model.ode
    if compiled == "auto":
        compiled = auto_compiled(ode)
    ode = compiled_alone(ode) if compiled == "ode" else (compile_function(ode) if compiled else ode)
    output = model.output
    if compiled and output.n_instructions() > AUTO_COMPILE_INSTRUCTIONS and compiler() is not None:
        output = compiled_alone(output)
    return ode, output


def auto_compiled(ode: ca.Function) -> bool | str:
    """``simulate``'s ``compiled="auto"`` for the right-hand side ``ode``: "ode" (compiled alone) above
    AUTO_COMPILE_INSTRUCTIONS when a C compiler exists; at or below it True when its library with the Jacobian is
    cached (``model.compiled.is_cached``), else False (the virtual machine)."""
    if ode.n_instructions() > AUTO_COMPILE_INSTRUCTIONS:
        return "ode" if compiler() is not None else False
    return is_cached(ode)


def _guarded_ode(model: Model, slope_sq_limit: float) -> tuple[ca.Function, ca.Function]:
    """``model.ode`` with its state frozen (xdot = 0) once the slope v_s^2 reaches slope_sq_limit at a quadrature
    node, or |tip deflection| the arm length: past the breakdown the integrator steps over a
    constant and the run ends at once (``simulate``); and ``measure(x) -> (max v_s^2, |v(l)| / l)``, the same test's
    quantities. It uses the modal coordinates only (v_s = Phi' q, v(l) = l phi(1) q: a few dozen instructions), so
    the guarded ode costs what the ode costs and compiles as fast."""
    return _guard(model.ode, tuple(model.state_names), model.modes, model.scene.arm.length, slope_sq_limit)


@functools.lru_cache(maxsize=64)
def _guard(ode: ca.Function, state_names: tuple, modes, length: float,
           slope_sq_limit: float) -> tuple[ca.Function, ca.Function]:
    from .modes import quadrature_tables
    tab = quadrature_tables(modes)
    x, u, p = (ca.SX.sym(n, ode.size1_in(i)) for i, n in enumerate(("x", "u", "p")))
    q = ca.vertcat(*[x[state_names.index(f"q{k + 1}")] for k in range(modes.n)])
    slope = ca.mtimes(ca.DM(tab.dphi), q)          # at the nodes, like the max_slope_sq output
    slope_sq, tip = ca.mmax(slope * slope), ca.fabs(ca.dot(ca.DM(tab.phi_tip), q))
    broken = ca.logic_or(slope_sq >= slope_sq_limit, tip >= 1.0)
    guarded = ca.Function("ode", [x, u, p], [ca.if_else(broken, ca.SX.zeros(ode.size1_in(0)), ode(x, u, p))],
                          ["x", "u", "p"], ["xdot"])
    return guarded, ca.Function("measure", [x], [ca.vertcat(slope_sq, tip)])


def _breakdown(measure: ca.Function, x: np.ndarray, slope_sq_limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Whether each state row of x (n, nx) is past the breakdown of ``_guarded_ode`` (n,) bool, and the measured
    (max v_s^2, |v(l)| / l) there (n, 2)."""
    values = np.array(measure.map(x.shape[0])(x.T)).T
    return (values[:, 0] >= slope_sq_limit) | (values[:, 1] >= 1.0), values


def _breakdown_reason(values: np.ndarray, slope_sq_limit: float, length: float) -> str:
    """The breakdown in words from the measured (max v_s^2, |v(l)| / l) of one state."""
    if values[0] >= slope_sq_limit:
        deg = math.degrees(math.asin(min(1.0, math.sqrt(slope_sq_limit))))
        return f"v_s^2 = {values[0]:.4g} >= {slope_sq_limit:g}: a slope past {deg:.3g} deg"
    return f"tip deflection {values[1] * length:.4g} m, longer than the {length:g} m arm"


def map_outputs(output: ca.Function, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """A model's ``output(x, u, p)`` (or a compiled copy of it) at states x (n, nx) and inputs u (n, nu) with the
    parameters p (np,), in one mapped call (the mapped Function is cached per Function and n): shape (n, ny)."""
    return np.array(_mapped(output, x.shape[0])(x.T, u.T, p)).T


@functools.lru_cache(maxsize=64)
def _mapped(fn: ca.Function, n: int) -> ca.Function:
    return fn.map(n)


def _slope_sq(model: Model, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """max over the arm of v_s^2 (n,) at states x (n, nx) and inputs u (n, nu)."""
    return map_outputs(model.output, x, u, p)[:, model.output_index("max_slope_sq")]


def failure_reason(exc: Exception) -> str:
    """Why a CasADi integrator call failed, from its RuntimeError: the last non-empty line of the message (SUNDIALS
    puts the reason there), at most 300 characters."""
    lines = [ln for ln in str(exc).splitlines() if ln.strip()]
    return lines[-1][:300] if lines else type(exc).__name__
