"""Batched forward simulation: many cases of one model structure integrated as one stacked ODE.

Cases that share a model structure (``model.dynamics.structure_key``) share the Functions ``ode(x, u, p)`` and
``output(x, u, p)`` and differ only in the parameter vector p (EI, hub inertia, motor, damping) and in their drive
signal. ``simulate_batch`` stacks B copies of the ode (``Function.map``, the compiled right-hand side of
``model.compiled`` with ``compiled=True``) into one ODE of B*nx states, each copy with its own p and its own
signal, and integrates it with one CVODES (or IDAS) call per segment. The integrator's fixed cost a step (CasADi
and SUNDIALS overhead, which dominates a single small model) is then shared by B cases.

Inputs are handled as in ``model.simulate``: linear-hold signals only; the integrator restarts at every case's
breakpoints (the union over the batch), and inside a segment each case's samples (``DriveSignal.segment``) feed a
linear lookup in the right-hand side. The samples are data of the lookup Function (one lookup per distinct sample
grid; cases with equal grids, such as rigid designs of one slew, share one), not integrator parameters: CasADi
copies the parameter vector into its work memory at every right-hand-side evaluation, which for B cases of
thousands of samples each was a large share of the run time. The lookups are built once a batch, on each case's
own pieces between its breakpoints; an integrator is built for each batch and segment.

Accuracy. The local error test is on the weighted RMS norm of the whole stacked vector, with the same rtol and
atol for every component as a single run. For identical copies this is exactly the single-run test; for
different cases the RMS lets one case's own local error exceed the batch's norm by up to sqrt(B) (one case much
harder than all others). In practice the copies' errors peak at different phases of their vibrations, so the
shared step cannot exploit any one case's quiet phases: a batch takes more steps than a single run, at a lower
order, and a batched case's global error is of the same order as its single run's (tests/test_batch.py measures
it against tight references); results differ from single runs within those errors. Dividing rtol and atol by
sqrt(B) would make each case pass its own single-run local test at every step, but costs time and is still not
a bound on the global error; it is not done.

Cost: BENCHMARKS.md, "Batch studies" (``scripts/bench_study.py``): the step and case costs against single runs,
the batch size, and the solver options checked and found no faster.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import casadi as ca
import numpy as np

from .compiled import compiled as compile_function
from .dynamics import Model
from .errors import InputError, SimulationFailed
from .simulate import DriveSignal, Trajectory, failure_reason, map_outputs
from .validity import Validity

BATCH_METHODS = ("cvodes", "adams", "idas")
"""The adaptive methods of ``model.simulate.METHODS``, the ones a batch integrates."""
BATCH_SIZE = 25
"""Default number of cases a batch. The cost a case is flat in B over 10..125 (BENCHMARKS.md, "Batch studies"): a
larger batch shares the per-step overhead more but takes more steps. 25 keeps a 250-case structure in ten batches
(load balance) and a failing case's batch small."""
BATCH_MAX_STEPS = 20000
"""Step limit of a batch between two output times, 1/10 of ``model.simulate``'s: a case that needs more fails
its batch early (the batch's work is B times a case's) and is then simulated alone, with the full limit."""


def simulate_batch(models: Sequence[Model], signals: Sequence[DriveSignal], t_end: float, *, t_out=None,
                   rtol: float = 1e-8, atol: float = 1e-10, method: str = "cvodes",
                   compiled: bool = False) -> list[Trajectory]:
    """Integrate B cases of one model structure from rest at theta = 0 over [0, t_end] [s] in one stacked ODE.

    models: B Models sharing one structure (their own p); signals: B linear-hold DriveSignals; t_out: output
    times (default 1 ms grid), common to all; rtol, atol, method (one of BATCH_METHODS), compiled: as in
    ``model.simulate.simulate``. Returns B Trajectories (the same class as ``simulate``'s; ``stats`` holds the
    batch's steps and size, and ``wall_time_s`` is the case's share, the batch's time over B). Raises
    SimulationFailed when the stacked integration fails (one case failing fails the batch: simulate the cases
    alone to isolate it), InputError for a batch it cannot integrate.
    """
    _check(models, signals, t_end, method)
    start = time.perf_counter()
    t_out = np.linspace(0, t_end, int(round(t_end * 1000)) + 1) if t_out is None else np.asarray(t_out, float)
    ode = compile_function(models[0].ode) if compiled else models[0].ode
    bounds = _bounds(signals, t_end)
    t, x_all, n_steps = _integrate(ode, models, signals, bounds, t_out, method, rtol, atol)
    nx = models[0].nx
    states = [x_all[k * nx:(k + 1) * nx].T for k in range(len(models))]
    outputs = [_outputs(m, s, t, x, compiled) for m, s, x in zip(models, signals, states)]
    stats = {"wall_time_s": (time.perf_counter() - start) / len(models), "segments": len(bounds) - 1,
             "nsteps": n_steps, "method": method, "rtol": rtol, "atol": atol, "batch_size": len(models)}
    return [Trajectory(t, x, y, u, m.state_names, m.output_names, m.input_names, True, "ok", dict(stats),
                       Validity.of_outputs(m.scene.model.level, t, y, m.output_names))
            for m, x, (u, y) in zip(models, states, outputs)]


def _integrate(ode, models, signals, bounds, t_out, method, rtol, atol) -> tuple[np.ndarray, np.ndarray, int]:
    """The stacked integration from rest over the segments ``bounds`` [s]: the times of t_out reached (n,), the
    stacked states there (B*nx, n) and the number of steps; SimulationFailed when a segment fails."""
    P = np.column_stack([m.p for m in models])
    x = np.concatenate([m.rest_state() for m in models])
    x_sym, t_sym, stacked = ca.MX.sym("x", x.size), ca.MX.sym("t"), ode.map(len(models))
    lookups = _lookups(signals, bounds[-1], t_sym, ode.size1_in(1))
    xs, ts, n_steps = [x[:, None]], [np.array([0.0])], 0
    for a, b in zip(bounds[:-1], bounds[1:]):
        grid = np.r_[a, t_out[(t_out > a) & (t_out < b)], b]
        F = _integrator(stacked, P, x_sym, t_sym, lookups, grid, method, rtol, atol)
        try:
            xf = np.array(F(x0=x)["xf"])
        except RuntimeError as exc:
            raise SimulationFailed(f"batch of {len(models)}: integrator failed in [{a:g}, {b:g}] s: "
                                   f"{failure_reason(exc)}") from None
        if not np.all(np.isfinite(xf)):
            raise SimulationFailed(f"batch of {len(models)}: non-finite state in [{a:g}, {b:g}] s")
        n_steps += int(F.stats().get("nsteps", 0))
        xs.append(xf)
        ts.append(grid[1:])
        x = xf[:, -1]
    t_all = np.concatenate(ts)
    keep = np.isin(t_all, t_out)
    return t_all[keep], np.hstack(xs)[:, keep], n_steps


def _check(models, signals, t_end, method) -> None:
    """InputError unless the batch is non-empty, of one structure, with linear-hold signals fitting the drive."""
    if not models or len(models) != len(signals):
        raise InputError(f"batch: {len(models)} models and {len(signals)} signals (need as many, at least one)")
    if method not in BATCH_METHODS:
        raise InputError(f"batch: method must be one of {BATCH_METHODS}, got {method!r}")
    if not (np.isfinite(t_end) and t_end > 0):
        raise InputError(f"t_end must be a positive finite time, got {t_end!r}")
    first = models[0]
    if any(m.ode is not first.ode for m in models):
        raise InputError("batch: the models do not share one model structure (model.dynamics.structure_key)")
    for s in signals:
        if s.hold != "linear":
            raise InputError(f"batch: only linear-hold signals (got hold {s.hold!r}); simulate it alone")
        if s.values.shape[1] != first.nu:
            raise InputError(f"drive signal has {s.values.shape[1]} column(s) {s.names}, the "
                             f"{first.scene.drive.kind} drive needs {first.input_names}")


def _bounds(signals: Sequence[DriveSignal], t_end: float) -> np.ndarray:
    """Segment bounds [s]: 0, every case's breakpoints inside (0, t_end), t_end (shape (n_segments + 1,))."""
    cuts = np.unique(np.concatenate([s.breakpoints() for s in signals]))
    return np.r_[0.0, cuts[(cuts > 0) & (cuts < t_end)], t_end]


def _lookups(signals: Sequence[DriveSignal], t_end: float, t: ca.MX, nu: int) -> list[tuple]:
    """The B drives at time t as ``(lo, hi, U, cases)``: each case's signal cut at its own breakpoints into pieces
    [lo, hi] [s] (``DriveSignal.segment``, smooth inside), one linear lookup (its samples stored in the Function)
    for every distinct piece grid, U (nu, len(cases)) the drives of the ``cases`` on it (built once a batch)."""
    groups: dict[bytes, tuple] = {}
    for k, s in enumerate(signals):
        own = _bounds([s], t_end)
        for lo, hi in zip(own[:-1], own[1:]):
            tk, vk = s.segment(lo, hi)
            groups.setdefault(tk.tobytes(), (tk, []))[1].append((k, vk))
    lookups = []
    for tk, cases in groups.values():
        f = ca.interpolant("drive", "linear", [tk], np.hstack([v for _, v in cases]).ravel())
        lookups.append((tk[0], tk[-1], ca.reshape(f(t), nu, len(cases)), [k for k, _ in cases]))
    return lookups


def _drive(lookups: list[tuple], a: float, b: float) -> ca.MX:
    """The B drives on the segment [a, b] [s] (inside one piece of every case): MX (nu, B) in case order."""
    active = [(U, cases) for lo, hi, U, cases in lookups if lo <= a and b <= hi]
    order = [k for _, cases in active for k in cases]
    U = ca.horzcat(*[U for U, _ in active])
    return U if order == sorted(order) else U[:, list(np.argsort(order))]


def _integrator(stacked: ca.Function, P: np.ndarray, x: ca.MX, t: ca.MX, lookups: list[tuple],
                grid: np.ndarray, method: str, rtol: float, atol: float) -> ca.Function:
    """The integrator over ``grid`` [s] (t0 first) of x = vec(X), X (nx, B) one case a column, at time t:
    X' = stacked(X, U, P) (the ode mapped B times), P (np, B), U the drives ``lookups`` (of t) on the segment."""
    X = ca.reshape(x, stacked.size1_in(0), P.shape[1])
    xdot = stacked(X, _drive(lookups, grid[0], grid[-1]), ca.DM(P))
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": BATCH_MAX_STEPS}
    if method == "adams":
        method, opts["linear_multistep_method"] = "cvodes", "adams"
    return ca.integrator("batch", method, {"x": x, "t": t, "ode": ca.vec(xdot)}, grid[0], list(grid[1:]), opts)


def _outputs(model: Model, signal: DriveSignal, t: np.ndarray, x: np.ndarray, compiled: bool):
    """A case's inputs u (n, nu) and outputs y (n, ny) at times t (n,) [s] and states x (n, nx), the output
    Function compiled with ``compiled``."""
    u = signal(t)
    output = compile_function(model.output) if compiled else model.output
    return u, map_outputs(output, x, u, model.p)

