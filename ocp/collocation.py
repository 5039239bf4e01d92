"""Collocation's mesh and its solver: the Lagrange tables of the collocation points, the mesh rule (how many
intervals resolve the modes, ``default_mesh``), and solving a transcription (``ocp.transcription``) with Ipopt or
fatrop (``solve``: solver options, fatrop's wall-time cap in a forked process, the fallback to Ipopt, the typed
outcome of a run).

Solvers: Ipopt (MUMPS) and fatrop (structure detection ``auto`` with the ``equality`` flags of the
transcription's rows), both given the NLP's derivatives built stage by stage (``ocp.stagewise``). ``solve``
raises ``model.errors.SolverFailed`` on any unsuccessful return (``NLPInfeasible`` when the solver found the NLP
infeasible).
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from model.analysis import coupled_frequencies
from model.dynamics import build_model
from model.errors import InputError, SolverFailed
from model.scene import Scene
from model.simulate import DriveSignal
from ocp.parallel import ChildStopped, Forked

SCHEMES = ("radau", "legendre")


def collocation_tables(degree: int, scheme: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Roots tau (d,), derivative matrix C (d+1, d), end weights D (d+1,) of the Lagrange
    basis on [0, tau_1..tau_d] (tau_0 = 0), and the quadrature weights B (d,) of the collocation points."""
    if scheme not in SCHEMES:
        raise InputError(f"scheme = {scheme!r}: must be one of {SCHEMES}")
    if not (isinstance(degree, int) and 1 <= degree <= 5):
        raise InputError(f"degree = {degree!r}: must be an integer in 1..5")
    tau = np.array(ca.collocation_points(degree, scheme))
    nodes = np.r_[0.0, tau]
    C = np.zeros((degree + 1, degree))
    D = np.zeros(degree + 1)
    B = np.zeros(degree)
    for j in range(degree + 1):
        others = np.delete(nodes, j)
        basis = np.poly1d([1.0])
        for r in others:
            basis *= np.poly1d([1.0, -r]) / (nodes[j] - r)
        D[j] = basis(1.0)
        deriv = basis.deriv()
        C[j] = deriv(tau)
    for j in range(degree):     # Gauss-Legendre / Radau weights: the basis on the collocation points only
        basis = np.poly1d([1.0])
        for r in np.delete(tau, j):
            basis *= np.poly1d([1.0, -r]) / (tau[j] - r)
        B[j] = basis.integ()(1.0)
    return tau, C, D, B


def oscillator_errors(y: float, degree: int, scheme: str) -> tuple[float, float]:
    """Per-interval errors of the collocation scheme on an undamped oscillator x' = i omega x, y = omega h.

    Returns (relative frequency error |arg R(iy) - y| / y, amplitude loss 1 - |R(iy)|) of the scheme's
    stability function R (one interval). Gauss-Legendre points lose no amplitude; Radau points damp, so a
    Radau mesh that under-resolves a mode lets the optimiser believe its vibration dies out.
    """
    tau, C, D, _ = collocation_tables(degree, scheme)
    z = 1j * y
    X = np.linalg.solve(C[1:, :].T - z * np.eye(degree), -C[0, :])
    R = D[0] + D[1:] @ X
    return abs(np.angle(R) - y) / y, 1.0 - abs(R)


def intervals_for(omegas, T: float, degree: int, scheme: str, phase_tol: float = 1e-2,
                  K_min: int = 60, K_max: int = 400) -> int | None:
    """Smallest K (a multiple of 10 in [K_min, K_max]; None if there is none) on which every angular frequency in
    ``omegas`` [rad/s] accumulates at most ``phase_tol`` of phase plus relative amplitude error over T [s]:
    omega T (ferr + loss) of ``oscillator_errors`` at y = omega T / K (and y < 2.5, inside one branch of arg)."""
    def resolved(K: int) -> bool:
        return all(w * T / K < 2.5 and w * T * sum(oscillator_errors(w * T / K, degree, scheme)) <= phase_tol
                   for w in omegas)
    return next((K for K in range(K_min, K_max + 1, 10) if resolved(K)), None)


MAX_K = 500
"""Most collocation intervals of the default mesh and its refinement; beyond, the degree is raised (DEGREES). The
default scene's 48 Hz second mode over 4 s needs K = 490 at degree 5 (``intervals_for``); at K = 400 its optimum
left 6.6x the residual (0.90 % of the rigid design's against 0.135 %) in the same 6 Ipopt iterations and time."""
DEGREES = (3, 4, 5)
"""Collocation degrees of the default mesh and its refinement, lowest first."""

def default_mesh(scene: Scene, T: float, degree: int | None = None, scheme: str = "legendre", modes: int = 2,
                 max_K: int = MAX_K) -> tuple[int, int, bool]:
    """(K, degree, resolved): the default mesh of a slew of T [s]: the first ``modes`` coupled modes of the
    scene's model resolved to 1e-2 rad of accumulated phase error (``intervals_for``) by the
    fewest intervals (60..max_K) at the lowest degree of DEGREES (or the given ``degree``) that can; K = max_K
    at the highest degree tried and resolved False when none can (the default scene's 48 Hz second mode over
    4 s needs degree 5 at K = 490: at degree 3 it would take 1,250 intervals). 60 intervals for a rigid model.
    A robust slew resolves the first mode only: its samples already span frequency errors far larger than the
    mesh's. The verification refines the mesh where the re-simulation disagrees."""
    if scene.model.rigid:
        return 60, degree or min(DEGREES), True
    omegas = coupled_frequencies(build_model(scene))[:modes]
    for d in ((degree,) if degree is not None else DEGREES):
        K = intervals_for(omegas, T, d, scheme, K_max=max_K)
        if K is not None:
            return K, d, True
    return max_K, d, False


def default_intervals(scene: Scene, T: float, degree: int = 3, scheme: str = "legendre", modes: int = 2) -> int:
    """The K of ``default_mesh`` at a given degree (MAX_K when that degree cannot resolve the modes)."""
    return default_mesh(scene, T, degree, scheme, modes)[0]


IPOPT_OPTIONS = {"print_level": 0, "sb": "yes", "tol": 1e-8, "max_iter": 500, "linear_solver": "mumps",
                 "mumps_pivtol": 1e-3, "mumps_permuting_scaling": 0}
"""Ipopt's options for the slew NLP. mumps_pivtol 1e-3 (Ipopt's default 1e-6 pivots for sparsity): with the
default, MUMPS's inertia count on these KKT systems was unreliable, Ipopt regularised the Hessian by ~1e-4 at
every iteration and crept (em-Ke0.2, 3 modes, 45 deg in 4 s: not converged in 240 s; lab-link 73 iterations);
pivoting for stability solves every case of scripts/bench_solvers_presets.py in 3-17 iterations.
mumps_permuting_scaling 0 (no maximum-weight matching in MUMPS's analysis): the matching took 5.5 of the 7 s
Ipopt spent before its first iteration on an 11-sample robust slew, and on every preset's slew the iterations
and the optimum are the same without it (the robust one: 31 -> 30 iterations; scripts/bench_mumps_scaling.py)."""


FATROP_OPTIONS = {"print_level": 0, "tol": 1e-8, "max_iter": 500}
"""fatrop's options for the slew NLP."""

SOLVERS = ("auto", "fatrop", "ipopt")
FATROP_MAX_VARIABLES = 6000
"""``solver="auto"`` takes fatrop for an NLP of at most this many variables, Ipopt above. Setting up CasADi's
fatrop interface (its block-sparsity bookkeeping) grows as ~n^2.3 with the n variables, ~0.3 s at 3,000 and 33 s
at 23,000 (the default scene's degree-5, K = 400 slew, where the solve itself takes 8 s), while Ipopt sets up in
milliseconds and its iterations cost the same as fatrop's on these NLPs (``scripts/bench_solver_setup.py``)."""


def resolved_solver(solver: str, n_variables: int) -> str:
    """The NLP solver ("fatrop" or "ipopt") that ``solver`` (one of SOLVERS) means for ``n_variables``."""
    if solver not in SOLVERS:
        raise InputError(f"solver = {solver!r}: must be one of {SOLVERS}")
    if solver == "auto":
        return "fatrop" if n_variables <= FATROP_MAX_VARIABLES else "ipopt"
    return solver


@dataclass(frozen=True, eq=False)
class CollocationSolution:
    """A solved transcription, unscaled (SI units).

    t (K+1,) knot times [s]; x (S, K+1, nx) states at the knots of each sample; t_colloc (K, d) collocation
    times; x_colloc (S, K, d, nx); u_knots: input values at the knots (K+1,) for the linear hold, per
    interval (K,) for zoh; u_colloc (K, d) input at the collocation points; current_colloc (S, K, d) and
    current_knots (S, K+1) [A] (NaN for a torque drive); vibration_energy (S,) [J] at T; objective (-);
    signal: the exported DriveSignal (same hold as transcribed); stats: solver, status, iterations,
    solve_time_s, fallback note; evaluation_s: the wall seconds the solver spent evaluating each NLP Function
    ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", ...: the solver's own statistics; the rest of
    solve_time_s is its set-up and linear algebra).
    """

    T: float
    theta_T: float
    t: np.ndarray
    x: np.ndarray
    t_colloc: np.ndarray
    x_colloc: np.ndarray
    u_knots: np.ndarray
    u_colloc: np.ndarray
    current_knots: np.ndarray
    current_colloc: np.ndarray
    vibration_energy: np.ndarray
    objective: float
    signal: DriveSignal
    solver: str
    status: str
    iterations: int
    solve_time_s: float
    note: str = ""
    w_opt: np.ndarray | None = field(default=None, repr=False)
    evaluation_s: dict = field(default_factory=dict)


class Outcome(enum.Enum):
    """How a solver run ended: converged fully, found the NLP (locally) infeasible, or failed otherwise."""

    SOLVED = "solved"
    INFEASIBLE = "infeasible"
    FAILED = "failed"


_OUTCOMES = {"Solve_Succeeded": Outcome.SOLVED, "Infeasible_Problem_Detected": Outcome.INFEASIBLE}
"""The outcome of each return status that is not a failure (Ipopt's names; fatrop's success "0" is renamed)."""


class NLPInfeasible(SolverFailed):
    """The solver found the slew NLP infeasible (``status`` and ``iterations`` as SolverFailed)."""


@dataclass(frozen=True, eq=False)
class SolverRun:
    """One nlpsol call: ``status`` (the solver's return status; fatrop's success as "Solve_Succeeded"),
    ``iterations``, the variables ``x`` (n_var,) and objective ``f`` as handed to the solver (None, NaN when the
    call raised) and ``evaluation_s`` the seconds spent in each NLP Function (``CollocationSolution``)."""

    status: str
    iterations: int
    x: np.ndarray | None
    f: float
    evaluation_s: dict = field(default_factory=dict)

    @property
    def outcome(self) -> Outcome:
        """Only full convergence is SOLVED: CasADi also flags Ipopt's Solved_To_Acceptable_Level (a looser
        tolerance met for 15 iterations) as success, which is a failure here."""
        return _OUTCOMES.get(self.status, Outcome.FAILED)


def _run(S: ca.Function, args: dict) -> SolverRun:
    try:
        res = S(**args)
    except RuntimeError as exc:
        st = S.stats()
        return SolverRun(st.get("return_status", str(exc).splitlines()[-1][:200]),
                         int(st.get("iter_count", 0) or 0), None, np.nan)
    st = S.stats()
    status = str(st.get("return_status", "?"))
    if st.get("success", False) and status == "0":     # fatrop reports its success as return status 0
        status = "Solve_Succeeded"
    evaluation_s = {k[len("t_wall_"):]: float(v) for k, v in st.items() if k.startswith("t_wall_nlp") and v}
    return SolverRun(status, int(st.get("iter_count", 0) or 0), np.array(res["x"]).ravel(), float(res["f"]),
                     evaluation_s)


def _options(name: str, options: dict | None) -> dict:
    return {**(IPOPT_OPTIONS if name == "ipopt" else FATROP_OPTIONS), **(options or {})}


def solve(tr, request, scaling, ps, guess: np.ndarray, weights: dict | None = None, solver: str = "ipopt",
          solver_options: dict | None = None, time_cap: float | None = None):
    """Solve the transcription ``tr`` (``ocp.transcription.Transcription``) for one ``request``
    (``SlewRequest``) with ``scaling`` (``Scaling``), ``ps`` one parameter vector per sample, ``guess`` from
    ``tr.pack_guess`` and the objective ``weights``; returns its ``CollocationSolution``.

    ``solver``: one of SOLVERS ("auto": ``resolved_solver``; ``solver_options`` over IPOPT_OPTIONS /
    FATROP_OPTIONS, for a named solver only); fatrop with
    ``time_cap`` [s] runs in a forked process that is stopped at the cap; when fatrop fails, is stopped or its
    process dies, Ipopt solves from the same guess (the solution's ``note`` says which).
    Raises NLPInfeasible when the solver found the NLP infeasible, SolverFailed on any other return than full
    convergence ("Solve_Succeeded"; Ipopt's "Solved_To_Acceptable_Level" is a failure here, and a fatrop run that
    ends so is re-solved by Ipopt).
    """
    P = tr.parameters(request, scaling, ps, weights)
    lbx, ubx, lbg, ubg = tr.bounds(request, scaling)
    args = dict(x0=np.clip(guess, lbx, ubx), p=P, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    note = ""
    if solver == "auto" and solver_options:
        raise InputError("solver_options are for a named solver (fatrop or ipopt), not solver = 'auto'")
    solver = resolved_solver(solver, tr.n_var)
    start = time.perf_counter()
    if solver == "fatrop":
        fatrop = tr.solver("fatrop", _options("fatrop", solver_options))
        why = []
        out = (_run(fatrop, args) if time_cap is None
               else call_with_time_cap(lambda: _run(fatrop, args), time_cap, on_stop=why.append))
        if out is None:
            note = f"fatrop's process {why[0]}; solved by Ipopt instead"
        elif out.outcome is not Outcome.SOLVED:
            note = f"fatrop failed ({out.status}); solved by Ipopt instead"
        if note:
            solver = "ipopt"
            out = _run(tr.solver("ipopt", _options("ipopt", None)), args)
    else:
        out = _run(tr.solver(solver, _options(solver, solver_options)), args)
    elapsed = time.perf_counter() - start
    if out.outcome is not Outcome.SOLVED:
        error = NLPInfeasible if out.outcome is Outcome.INFEASIBLE else SolverFailed
        raise error(f"{solver} did not solve the slew NLP (K = {tr.K}, degree {tr.d})", out.status, out.iterations)
    return replace(_solution(tr, out.x, out.f / tr.objective_scale, request, scaling, ps, solver,
                           out.status, out.iterations, elapsed, note), evaluation_s=out.evaluation_s)


def _solution(tr, v, objective: float, request, scaling, ps, solver: str, status: str, iterations: int,
              solve_time_s: float, note: str) -> CollocationSolution:
    """The CollocationSolution (SI units) of tr's solver's variables ``v`` (n_var,) and solver stats."""
    xk, xc, u, Tt = tr.unpack(v)
    T_act = request.T * Tt if Tt is not None else request.T
    K, d = tr.K, tr.d
    t = np.linspace(0.0, T_act, K + 1)
    tc = (np.arange(K)[:, None] + tr.tau[None, :]) * (T_act / K)
    x_knots, x_coll = xk * scaling.xscale, xc * scaling.xscale
    u_phys = u * scaling.u_scale
    if tr.opts.hold == "linear":
        u_coll = u_phys[:-1, None] + tr.tau[None, :] * np.diff(u_phys)[:, None]
        signal = DriveSignal(t, u_phys[:, None], hold="linear", names=tr.models[0].input_names)
        u_k = u_phys
    else:
        u_coll = np.repeat(u_phys[:, None], d, axis=1)
        signal = DriveSignal(np.r_[t[:-1], t[-1]], np.r_[u_phys, 0.0][:, None], hold="zoh",
                             names=tr.models[0].input_names)
        u_k = np.r_[u_phys, 0.0]
    cur_c = np.full((tr.S, K, d), np.nan)
    cur_k = np.full((tr.S, K + 1), np.nan)
    E = np.zeros(tr.S)
    for s, m in enumerate(tr.models):
        if tr.voltage:
            ci = m.output_index("current")
            yc = np.array(m.output.map(K * d)(x_coll[s].reshape(-1, tr.nx).T, u_coll.reshape(1, -1), ps[s]))
            cur_c[s] = yc[ci].reshape(K, d)
            yk = np.array(m.output.map(K + 1)(x_knots[s].T, u_k.reshape(1, -1), ps[s]))
            cur_k[s] = yk[ci]
        E[s] = float(m.output(x_knots[s, -1], np.zeros(m.nu), ps[s])[m.output_index("vibration_energy")])
    return CollocationSolution(T_act, request.theta_T, t, x_knots, tc, x_coll, u_phys, u_coll, cur_k, cur_c, E,
                               objective, signal, solver, status, iterations, solve_time_s, note, v)



def call_with_time_cap(fn, cap: float, on_stop=None):
    """``fn()`` run in a forked child process (``ocp.parallel.Forked``: the fork shares fn's state; only the result
    is pickled back); an exception of ``fn`` is raised again here. None if the child did not return within ``cap``
    [s] of wall time (it is then killed) or died first (a signal, a non-zero exit): ``on_stop(reason)`` is then
    called with "was stopped at the <cap> s time cap" or "died (signal N)" / "died (exit status N)".

    It works in daemonic processes (Dask workers). Forking a multi-threaded process (a Dask worker) could leave the
    child waiting on a lock another thread held; the cap bounds that too."""
    try:
        return Forked(fn, beside=False).result(timeout=cap)
    except ChildStopped as stop:
        if on_stop is not None:
            on_stop(stop.reason)
        return None
