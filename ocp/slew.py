"""Optimal rest-to-rest slews by direct collocation (``ocp.transcription``), verified by forward simulation.

``optimal_slew(scene, theta_T, T, vmax, imax)`` designs a piecewise-linear (or piecewise-constant) drive on
the scene's own model and returns a ``SlewResult`` whose ``signal`` is exactly the transcribed input.
A slew is only reported after verification: the signal is re-simulated by CVODES on the same scene and on a
higher-fidelity one (``ocp.verify.high_fidelity``) and judged by its verdicts (``SlewResult.verdicts``); if the
same-model residual vibration energy at T is clearly worse than the collocation promised, the mesh is refined
(K doubled, then the degree raised) and the NLP re-solved, and the result says when refinement stopped at its
limits. Any sign of theta_T.

The fast electrical pole (``electrical``): "keep" optimises with the current state (Radau collocation is
L-stable, so a stiff current is resolved consistently); "eliminate" optimises on ``model.inductance =
false`` (algebraic current) and verifies on the scene's inductance model; "auto" eliminates only when
L_a/R_a is below 2 % of the interval length T/K, i.e. when the pole is far faster than anything the mesh
can represent (lab-link: 0.07 ms vs 6 ms; em-*: 2 ms vs 22 ms is kept).

Also here: robust slews (one input, parameter samples across a band: the mean or worst sample's residual, then
a dense check of the band), and minimum-time slews (robust: a search over T of robust slews).

``optimal_slew`` runs in steps, one job each: the mesh (``_mesh``), the rigid-body bound on the time, the solves
(``_solve``) inside the bounded refinement loop (``_refined_solve``, over ``refinement_meshes``), and the verification
(``ocp.slew_result.verify_slew``). What the NLP is built from is ``ocp.slew_setup``; the NLP itself
``ocp.transcription``; its solver ``ocp.collocation``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from model.compiled import compiler
from model.errors import InfeasibleSlew, InputError, SolverFailed
from model.scene import Scene
from model.simulate import DriveSignal, simulate
from ocp.baselines import shaper_tuning
from ocp.collocation import (DEGREES, MAX_K, CollocationSolution, NLPInfeasible, default_mesh,
                             solve)
from ocp.inverse import peak_values, resolve_limits, rigid_design, round_up, shortest_feasible_time
from ocp.profiles import make_profile
from ocp.shaping import make_shaper
from ocp.bands import INSENSITIVITY_LEVEL
from ocp.minimum_time import minimum_time_slew, rigid_minimum_time
from ocp.slew_result import SlewResult, check_band, verify_slew
from ocp.slew_setup import (guess_from_solution, on_nominal_modes, optimisation_scene, rigid_reference, robust_band,
                             sample_models, sample_scenes, sample_values)
from ocp.transcription import Options, SlewRequest, transcribe
from ocp.verify import LIMIT_RTOL, exceeds, verify

log = logging.getLogger(__name__)
"""Progress of the long steps (INFO): ``flexarm slew`` shows it on stderr with the elapsed time."""

REFINE_TOL = 1e-4
"""Refine the mesh while the re-simulated vibration energy at T is above this fraction of the rigid design's
(an amplitude of 1 % of the rigid residual), and above 4 x what the collocation promised."""

CURRENT_RETRIES = 2
"""How often a slew whose re-simulated peak current breaks imax is solved again with the NLP's current bound
lowered by that overshoot: the NLP bounds the current at its collocation points and knots only, and between them,
or with the motor inductance an optimisation scene may leave out, it reads higher (em-Ke0.2's minimum-time slew at
10 A: 10.06 A re-simulated)."""
DEFAULT_WEIGHTS = {"vib": 1.0, "smooth": 1e-6, "kink": 1e-7, "copper": 0.0, "time": 1.0}
"""Objective weights (see ocp.transcription): vibration energy at T over E_ref (the rigid design's peak
vibration energy during the slew), slope int (du~/dtau)^2 dtau and kinks int (d^2u~/dtau^2)^2 dtau of
u~ = u / u_scale (tau = t / T), copper losses.

The kink penalty keeps the modes the model does not know to 1e-3 unexcited instead of cancelled by timing,
which their truncation error undoes; too heavy, it stops the first mode's cancellation. Residual as % of the
rigid design's on the scene / the high-fidelity scene (no kink penalty -> kink 1e-8, 1e-7, 1e-6, 1e-4):
em-cantilever 45 deg in 4 s, 24 V / 10 A, K = 400, degree 5: 3 modes 2.0 / 33 % -> -, 0.90 / 0.86 %,
1.4 / 1.5 %, - (ZV 2.4 / 3.7 %); with 2 modes (mode 2 9 % off) 0.10 / 127 % -> 0.02 / 3.1 %, -, 0.13 / 2.3 %,
3.2 / 7.2 % (ZVD 1.3 / 2.6 %); a slope weight of 1e-3 instead leaves 0.10 / 127 % (a slope penalty still lets
the optimum carry content at the modes' frequencies). em-Ke0.2 in 2.2 s: 0.02 / 0.72 % -> -, 0.11 / 0.48 %,
0.86 / 1.06 %; jsv-3m 30 deg in 2 s: -> 0.28 / 1.0 %, 0.41 / 1.1 %, 2.4 / 3.2 %.
scripts/bench_presets_vs_baselines.py measures every preset against the baselines."""
ROBUST_WEIGHTS = {"smooth": 1e-9, "kink": 1e-10}
"""A robust slew's slope and kink weights (over DEFAULT_WEIGHTS): one input cannot bring every sample as close to
rest as a nominal optimum brings one arm, and at DEFAULT_WEIGHTS' 1e-6 / 1e-7 the smoothness terms, not the band,
set its worst residual. Worst
residual over the band on the scene (41 points) / the high-fidelity scene (5 points), default weights -> these:
em-Ke0.2, pi/4 in 2.2 s at 24 V / 10 A, EI x 0.64..1.44, robust default mesh: 97 / 91 um -> 33 / 34 um; jsv-3m,
pi/6 in 2 s, EI +-20 %: 491 / 479 um -> 33 / 30 um (``scripts/bench_robust_targets.py``, BENCHMARKS.md); at the
minimum time's edge, em-Ke0.2 EI +-10 % in 1.84 s on K = 160, see ``scripts/bench_robust_weights.py``. The nominal
slews keep DEFAULT_WEIGHTS, whose kink term keeps the modes the model does not know unexcited."""


@dataclass(frozen=True, eq=False)
class _Slew:
    """What every solve of one optimal slew shares: the scene and its robust samples (optimisation scenes),
    the request, the optimisation scene and the electrical choice made for it (``optimisation_scene``), the band
    ({field: (lo, hi)}, {} for one arm), the NLP's structure options and objective weights, the solver and its
    options."""

    scene: Scene
    samples: tuple[Scene, ...]
    request: SlewRequest
    optimisation_scene: Scene
    electrical_choice: str
    band: dict
    electrical: str
    scheme: str
    hold: str
    worst_case: bool
    compiled: bool | str
    weights: dict
    solver: str
    solver_options: dict | None
    time_cap: float | None
    raise_infeasible: bool


@dataclass(frozen=True, eq=False)
class _Refined:
    """The refinement loop's outcome: the last solution, its mesh, the (K, degree, E_collocation, E_simulated)
    history, the notes, the total solve time [s] and whether the mesh was resolved."""

    solution: CollocationSolution
    K: int
    degree: int
    history: list
    notes: list
    total_solve_time_s: float
    mesh_resolved: bool


def optimal_slew(scene: Scene, theta_T: float, T: float, vmax: float | None = None, imax: float | None = None,
                 *, K: int | None = None, degree: int | None = None, scheme: str = "legendre",
                 hold: str = "linear", solver: str = "auto", weights: dict | None = None,
                 electrical: str = "auto", robust: dict | None = None, worst_case: bool = True,
                 theta_dot_max: float | None = None, tip_max: float | None = None, verify_result: bool = True,
                 refine: bool = True, max_K: int = MAX_K, fatrop_time_cap: float | None = 300.0,
                 solver_options: dict | None = None, raise_infeasible: bool = True,
                 compiled: bool | str = "auto") -> SlewResult:
    """The optimal rest-to-rest slew of ``theta_T`` [rad] (either sign) in ``T`` [s] on ``scene`` under
    |V| <= vmax [V] (the input bound: N m for a torque drive) and |i| <= imax [A] (defaults: the scene's limits;
    imax is an InputError for a torque drive).

    Mesh: K intervals and collocation ``degree`` (1..5) on ``scheme`` points (Legendre by default: no numerical
    damping of the modes; Radau damps an under-resolved mode, which the optimiser then relies on). By default
    (``default_mesh``) the first two coupled modes (one for a robust slew) are resolved to 1e-2 rad of phase over
    the slew with the lowest degree of DEGREES that does it within ``max_K`` intervals. Input ``hold``. While the
    re-simulated vibration energy at T exceeds both 4 x the collocation's and REFINE_TOL x the rigid design's, the
    mesh is refined: K doubled up to ``max_K``, then the degree raised up to 5; when neither is possible the
    result says so (``mesh_resolved`` False and the note). ``robust``: {dotted scene field: (lo, hi)} absolute
    values, or {field: fraction} (relative +-fraction; absolute 0..fraction where the nominal is 0), e.g.
    {"arm.EI": (60.0, 90.0)} -> the nominal and the band's samples (``ocp.slew_setup.sample_scenes``) share the
    input, minimising the worst (``worst_case``) or mean vibration energy. ``compiled``: the NLP's stage derivatives as
    compiled C code (True), in CasADi's virtual machine (False) or "auto" (``ocp.stagewise``). Raises
    InfeasibleSlew (with ``shortest_time``) when no input within the limits reaches theta_T at rest in T,
    SolverFailed when the solver does not converge. The result carries its verdicts (``SlewResult.verdicts``).
    """
    if not (math.isfinite(T) and T > 0 and math.isfinite(theta_T) and theta_T != 0):
        raise InputError(f"slew of {theta_T!r} rad in {T!r} s: need T > 0 and theta_T != 0")
    if scene.drive.kind == "angle":
        raise InputError("optimal slews need a voltage or torque drive")
    vmax, imax = resolve_limits(scene, vmax, imax)
    band = robust_band(scene, robust)
    K, degree, note = _mesh(scene, T, K, degree, scheme, bool(band), max_K)
    slew = _prepare(scene, SlewRequest(T, theta_T, vmax, imax, theta_dot_max, tip_max), band, K,
                    electrical=electrical, scheme=scheme, hold=hold, worst_case=worst_case, compiled=compiled,
                    weights=weights, solver=solver, solver_options=solver_options, time_cap=fatrop_time_cap,
                    raise_infeasible=raise_infeasible)
    done = _refined_solve(slew, refinement_meshes(K, degree, max_K), verify_result and refine, max_K)
    return _within_current_limit(_result(slew, done, note, verify_result), _resolver(slew, max_K))


def _prepare(scene: Scene, request: SlewRequest, band: dict, K: int, *, electrical: str, scheme: str, hold: str,
             worst_case: bool, compiled, weights: dict | None, solver: str, solver_options: dict | None,
             time_cap: float | None, raise_infeasible: bool) -> _Slew:
    """The ``_Slew`` of one request on K intervals: its optimisation scene and samples, the objective weights
    (DEFAULT_WEIGHTS, ROBUST_WEIGHTS over them for a band, then ``weights``), after an InfeasibleSlew when
    (``raise_infeasible``) the request is shorter than the rigid-body minimum time under its limits."""
    opt_scene, choice = optimisation_scene(scene, request.T, K, electrical)
    r = request
    if raise_infeasible and not _cycloid_within_limits(scene, r.theta_T, r.T, r.umax, r.imax):
        log.info("optimal slew: the rigid-body minimum time under the limits (is the request feasible?)")
        rigid_min = rigid_minimum_time(scene, r.theta_T, r.umax, r.imax)
        if rigid_min is not None and r.T < rigid_min * (1 - 1e-6):
            raise _infeasible(scene, request, rigid_min)
    w = {**DEFAULT_WEIGHTS, **(ROBUST_WEIGHTS if band else {}), **(weights or {})}
    return _Slew(scene, tuple(sample_scenes(opt_scene, band)), request, opt_scene, choice, band, electrical,
                 scheme, hold, worst_case, compiled, w, solver, solver_options, time_cap, raise_infeasible)


def _result(slew: _Slew, done: _Refined, notes: list[str], verify_result: bool = True) -> SlewResult:
    """The SlewResult of a solved ``_Slew`` (verified: ``verify_slew``), ``notes`` before the solves' own."""
    sol, r = done.solution, slew.request
    res = SlewResult(slew.scene, r.theta_T, r.T, sol.signal, sol.solver, sol.status, sol.iterations,
                     sol.solve_time_s, done.total_solve_time_s, sol.objective, sol, done.K, done.degree, slew.scheme,
                     slew.hold, slew.optimisation_scene, slew.electrical_choice, r.umax, r.imax,
                     refinements=done.history, note="; ".join(notes + done.notes), robust=slew.band or None,
                     robust_samples=sample_values(slew.samples, slew.band) if slew.band else (),
                     robust_modes=("nominal" if on_nominal_modes(slew.band) else "own") if slew.band else None,
                     mesh_resolved=done.mesh_resolved)
    return verify_slew(res) if verify_result else res


def _resolver(slew: _Slew, max_K: int, finish=None):
    """``resolve(nlp_imax, previous result)`` for ``_within_current_limit``: the slew solved again on the previous
    result's mesh with the NLP's current bound at nlp_imax [A], warm-started from it, and verified (``finish(slew,
    done)``: ``_result``'s full verification by default)."""
    finish = finish or (lambda tight, done: _result(tight, done, []))

    def resolve(nlp_imax: float, prev: SlewResult) -> SlewResult:
        tight = dataclasses.replace(slew, request=dataclasses.replace(slew.request, imax=nlp_imax))
        again = _refined_solve(tight, [(prev.K, prev.degree)], False, max_K, start=prev.collocation)
        done = dataclasses.replace(again, history=prev.refinements + again.history, notes=[prev.note] * bool(prev.note),
                                   total_solve_time_s=prev.total_solve_time_s + again.total_solve_time_s,
                                   mesh_resolved=prev.mesh_resolved)
        return dataclasses.replace(finish(tight, done), imax=slew.request.imax)
    return resolve


def _cycloid_within_limits(scene: Scene, theta_T: float, T: float, vmax, imax) -> bool:
    """Whether the rigid cycloidal design of theta_T [rad] in T [s] keeps its input within vmax and its current
    within imax: then the rigid arm has an input within the limits, T is at least the rigid-body minimum time, and
    that minimum (a 1.2 s collocation of the default scene) need not be computed to know the request feasible."""
    peaks = peak_values(scene, make_profile("cycloidal", theta_T, T))
    peak_input = peaks["voltage" if scene.drive.kind == "voltage" else "torque"]
    return ((vmax is None or peak_input <= vmax)
            and (imax is None or peaks.get("current") is None or peaks["current"] <= imax))


def _within_current_limit(res: SlewResult, resolve) -> SlewResult:
    """``res``, or while its re-simulated peak current (scene or high-fidelity scene) breaks imax, up to
    CURRENT_RETRIES times ``resolve(nlp_imax, previous result)``: the slew solved again with the NLP's current
    bound lowered by the overshoot. The result's imax stays the request's; its note says what was done, and when
    the tighter bound has no solution the last result is kept (its verdict says that it breaks imax)."""
    nlp_imax, notes = res.imax, []
    for _ in range(CURRENT_RETRIES if res.imax is not None and res.verification else 0):
        peak = max((v.peak_current for v in res.verification.values() if v.peak_current is not None), default=None)
        if not exceeds(peak, res.imax):
            break
        nlp_imax *= res.imax / peak * (1 - LIMIT_RTOL / 2)
        log.info(f"re-simulated peak current {peak:.4g} A > imax {res.imax:g} A: solving again with the NLP's "
                 f"current bound at {nlp_imax:.4g} A")
        try:
            again = resolve(nlp_imax, res)
        except (InfeasibleSlew, SolverFailed) as exc:
            notes.append(f"re-simulated peak current {peak:.4g} A > imax; with the NLP's bound at {nlp_imax:.4g} A "
                         f"no slew was found ({exc})")
            break
        notes.append(f"re-simulated peak current {peak:.4g} A > imax: the NLP's current bound lowered to "
                     f"{nlp_imax:.4g} A")
        res = again
    return dataclasses.replace(res, note="; ".join([res.note] * bool(res.note) + notes)) if notes else res


def _mesh(scene: Scene, T: float, K: int | None, degree: int | None, scheme: str, robust: bool,
          max_K: int) -> tuple[int, int, list[str]]:
    """(K, degree, note) of a request: as given, the missing ones from ``default_mesh`` (the first two coupled
    modes, one for a robust slew); the note says when the default cannot resolve them."""
    if K is not None and degree is not None:
        return K, degree, []
    modes = 1 if robust else 2
    K_auto, degree_auto, resolved = default_mesh(scene, T, degree, scheme, modes=modes, max_K=max_K)
    note = [] if resolved or K is not None else [
        f"the first {modes} coupled modes are not resolved by K <= {max_K} at degree {degree_auto} (1e-2 rad of phase)"]
    return K if K is not None else K_auto, degree if degree is not None else degree_auto, note


def refinement_meshes(K: int, degree: int, max_K: int) -> list[tuple[int, int]]:
    """The mesh (K, degree) and its refinements in order: K doubled while 2 K <= max_K, then the degree raised by
    one up to max(DEGREES)."""
    Ks = [K * 2 ** i for i in range(int(max_K).bit_length() + 1) if i == 0 or K * 2 ** i <= max_K]
    return [(k, degree) for k in Ks] + [(Ks[-1], d) for d in range(degree + 1, max(DEGREES) + 1)]


def _solve(slew: _Slew, K: int, degree: int, prev: CollocationSolution | None):
    """(solution, nominal model, the rigid design's vibration energy at T on it [J]) of one solve on the mesh
    (K, degree), warm-started from ``prev`` (else the rigid design)."""
    log.info(f"optimal slew: building the NLP (K = {K}, degree {degree}, {len(slew.samples)} sample(s))")
    models = sample_models(slew.samples, slew.band)
    request = slew.request
    tr = transcribe(models, Options(K=K, degree=degree, scheme=slew.scheme, hold=slew.hold,
                                    worst_case=slew.worst_case and len(models) > 1,
                                    state_bounds=request.thd_max is not None or request.tip_max is not None,
                                    compiled=slew.compiled))
    ref = rigid_reference(models, request, tr)
    guess = (tr.pack_guess(ref.xk, ref.xc, ref.u) if prev is None
             else guess_from_solution(tr, prev, ref.scaling, request.T))
    sol = solve(tr, request, ref.scaling, [m.p for m in models], guess, slew.weights, slew.solver,
                slew.solver_options, slew.time_cap)
    log.info(f"optimal slew: {sol.solver} {sol.status} in {sol.iterations} iterations, {sol.solve_time_s:.2f} s")
    return sol, models[0], ref.E_rigid_T[0]


def _refined_solve(slew: _Slew, meshes: list[tuple[int, int]], refine: bool, max_K: int,
                   start: CollocationSolution | None = None) -> _Refined:
    """Solve on each mesh of ``meshes`` in turn (the first warm-started from ``start``, else the rigid design)
    while (``refine``) the re-simulated vibration energy at T exceeds both 4 x the collocation's and REFINE_TOL x
    the rigid design's; mesh_resolved False when the last mesh still does. An infeasible NLP is an InfeasibleSlew
    (with the shortest time when the first solve found it)."""
    history, notes, total, sol = [], [], 0.0, start
    T = slew.request.T
    for n, (K, degree) in enumerate(meshes):
        try:
            sol, model, E_rigid = _solve(slew, K, degree, sol)
        except NLPInfeasible:
            if not slew.raise_infeasible:
                raise
            r = slew.request
            # the minimum-time slew knows the input and current limits only: under a theta_dot or tip bound its
            # time is not a feasible one
            shortest = (minimum_time_slew(slew.scene, r.theta_T, r.umax, r.imax, electrical=slew.electrical).T
                        if n == 0 and start is None and r.thd_max is None and r.tip_max is None else None)
            raise _infeasible(slew.scene, r, shortest) from None
        total += sol.solve_time_s
        if sol.note:
            notes.append(sol.note)
        if not refine:
            history.append({"K": K, "degree": degree, "E_collocation": float(sol.vibration_energy.max()),
                            "E_simulated": None})
            return _Refined(sol, K, degree, history, notes, total, True)
        # refinement check on the optimisation model itself (the transcription's own promise)
        E_sim = _simulated_energy_at_T(model, sol.signal, T)
        E_col = float(sol.vibration_energy[0])
        history.append({"K": K, "degree": degree, "E_collocation": E_col, "E_simulated": E_sim})
        if E_sim <= max(4.0 * E_col, REFINE_TOL * E_rigid):
            return _Refined(sol, K, degree, history, notes, total, True)
        why = (f"K = {K}, degree {degree}: simulated E(T) {E_sim:.3g} J > 4 x collocation {E_col:.3g} J and "
               f"{REFINE_TOL:g} x the rigid design's")
        if n + 1 < len(meshes):
            notes.append(f"{why}; refined to K = {meshes[n + 1][0]}, degree {meshes[n + 1][1]}")
    notes.append(f"{why}; refinement stopped at max_K = {max_K} and degree {degree}: the mesh is under-resolved")
    return _Refined(sol, K, degree, history, notes, total, False)


def _simulated_energy_at_T(model, signal: DriveSignal, T: float) -> float:
    """The vibration energy [J] at T of ``signal`` re-simulated on ``model`` (compiled as ``simulate``'s "auto"
    says: the library the slew's checks compile for the scene serves here too)."""
    traj = simulate(model, signal, T, t_out=np.array([0.0, T]), compiled="auto")
    return float(traj["vibration_energy"][-1])


def _infeasible(scene: Scene, r: SlewRequest, shortest: float | None) -> InfeasibleSlew:
    """The InfeasibleSlew of request ``r``, naming every limit it has; ``shortest`` [s]: the shortest time found
    under its input and current limits, its ``shortest_time`` unless the request also has a theta_dot or tip
    bound (then it is a lower bound only, said in the message)."""
    unit = "V" if scene.drive.kind == "voltage" else "N m"
    limits = ((r.umax, "vmax {:g} " + unit), (r.imax, "imax {:g} A"), (r.thd_max, "|theta_dot| <= {:g} rad/s"),
              (r.tip_max, "|tip deflection| <= {:g} m"))
    lim = ", ".join(text.format(value) for value, text in limits if value is not None)
    msg = f"no slew of {math.degrees(r.theta_T):g} deg in {r.T:g} s on {scene.name} stays within {lim or 'the limits'}"
    state_bounds = r.thd_max is not None or r.tip_max is not None
    if shortest is not None:
        msg += (f"; it takes at least {round_up(shortest):g} s under vmax and imax alone" if state_bounds
                else f"; the shortest feasible time found is {round_up(shortest):g} s")
    return InfeasibleSlew(msg, None if state_bounds else shortest)


# ---- minimum time -------------------------------------------------------------------------------------------

MINIMUM_TIME_RTOL = 5e-3
"""A robust minimum-time search stops when its bracket [T_lo, T_hi] is narrower than this fraction of T_hi (9 ms
on em-Ke0.2's 1.8 s slews: four solves from the shaped bang-bang's time)."""
MINIMUM_TIME_WIDENINGS = 4
"""How often the search's upper end T_hi moves to twice its distance from the rigid-body bound when no robust slew
meets the residual there (em-Ke0.2: 1.837 -> 1.949 -> 2.174 ... s, at most 16 x the EI shaper's duration on)."""


def verified_minimum_time(scene: Scene, theta_T: float, vmax=None, imax=None, *, robust: dict | None = None,
                          residual_max: float | None = None, **options) -> SlewResult:
    """The minimum-time slew as a verified SlewResult, its T the slew time; ``minimum_time`` in its summary: T [s],
    the rigid-body bound under the same limits (``rigid_minimum_time``) and what a shaper user would do, the rigid
    bang-bang passed through the ZVD and EI shapers tuned to the drive-connected mode (the bound plus each
    shaper's duration [s]).

    One arm: the free-time NLP (``minimum_time_slew``, ``options`` passed on) with its vibration driven to zero.
    A band (``robust`` as in ``optimal_slew``): the shortest T at which one input, shared by the band's samples,
    leaves at most ``residual_max`` [m] on the dense checks of the band on the scene and on the high-fidelity
    scene (``_robust_minimum_time``; default
    5 % of the yardstick, ``robust_yardstick``); ``options``: K, degree, scheme, solver, compiled of its solves."""
    vmax, imax = resolve_limits(scene, vmax, imax)
    band = robust_band(scene, robust)
    if residual_max is not None and not band:
        raise InputError(f"residual_max = {residual_max!r}: only a robust minimum-time slew has one (give a band)")
    bound = rigid_minimum_time(scene, theta_T, vmax, imax)
    if bound is None:
        raise InputError("a minimum-time slew needs vmax or imax")
    times = {"rigid_bound": bound}
    if not scene.model.rigid:
        f, zeta = shaper_tuning(scene)
        times.update({f"{name}_shaped_bang_bang": bound + make_shaper(name, f, zeta).duration
                      for name in ("zvd", "ei")})
    if band:
        return _robust_minimum_time(scene, theta_T, vmax, imax, band, residual_max, times, options)

    def result(nlp_imax, prev: SlewResult | None = None) -> SlewResult:
        mt = minimum_time_slew(scene, theta_T, vmax, nlp_imax, **options)
        sol = mt.solution
        K = sol.t.size - 1
        opt_scene, choice = optimisation_scene(scene, mt.T, K, options.get("electrical", "auto"))
        total = sol.solve_time_s + (prev.total_solve_time_s if prev is not None else 0.0)
        return verify_slew(SlewResult(scene, theta_T, mt.T, sol.signal, sol.solver, sol.status, sol.iterations,
                                      sol.solve_time_s, total, sol.objective, sol, K, sol.x_colloc.shape[2],
                                      options.get("scheme", "legendre"), "linear", opt_scene, choice, vmax, imax,
                                      note=sol.note, minimum_time={"T": mt.T, **times}))

    return _within_current_limit(result(imax), result)


def robust_yardstick(scene: Scene, theta_T: float, vmax, imax) -> float:
    """The residual amplitude [m] of the rigid cycloidal design on the nominal scene at its shortest time within
    the limits (``shortest_feasible_time``): the slew a user of the rigid design would run, the yardstick of a
    robust minimum-time slew's residual (issue 13: a fixed number per case, not the rigid residual at each
    sample)."""
    T = shortest_feasible_time(scene, "cycloidal", theta_T, vmax, imax)
    return verify(scene, rigid_design(scene, make_profile("cycloidal", theta_T, T)).signal, T,
                  theta_T).metrics.residual_amplitude


def _robust_minimum_time(scene: Scene, theta_T: float, vmax, imax, band: dict, residual_max: float | None,
                         times: dict, options: dict) -> SlewResult:
    """The robust minimum-time slew: bisection on T of fixed-time robust slews (``optimal_slew``'s NLP, no
    refinement), each judged by the dense checks of the band a verification makes (``ocp.slew_result.check_band``,
    on the scene and on the high-fidelity scene): T is acceptable when the solve succeeds, its re-simulated
    current on the scene stays within imax (a solve that breaks it is solved again with a lower NLP bound,
    ``_within_current_limit``, before its band is checked) and the worst residual on both checks is at most
    ``residual_max`` [m]. The bracket starts at [rigid-body bound, EI-shaped bang-bang time] (1.25 x the bound on
    a rigid model; the upper end widened up to MINIMUM_TIME_WIDENINGS times until acceptable) and ends within
    MINIMUM_TIME_RTOL. Every solve is the same NLP (the robust default mesh at the first upper end, or K / degree
    as given; point blocks compiled where a C compiler is, for ``compiled="auto"``), warm-started from the
    acceptable solution nearest in time. The slew at the bracket's upper end is then verified as any slew
    (``verify_slew``; kept within imax on the high-fidelity scene as well); should that find it beyond the limits,
    the search goes on above it. ``minimum_time`` in its summary also holds ``residual_max`` and the ``search`` (T,
    acceptable, worst residual on the scene and on the high-fidelity scene [m], solver status of each solve, a
    note where it broke imax or failed its verification). One free-time NLP for the whole band did not converge in
    500 Ipopt iterations (~20 min, em-Ke0.2, EI +-10 %); a fixed-time one does in 30-55. InfeasibleSlew when no T
    up to the widened upper end is acceptable (as often as the verification turned one down)."""
    if residual_max is None:
        residual_max = INSENSITIVITY_LEVEL * robust_yardstick(scene, theta_T, vmax, imax)
    elif not (math.isfinite(residual_max) and residual_max > 0):
        raise InputError(f"residual_max = {residual_max!r}: must be a finite length > 0 [m]")
    opts = {"K": None, "degree": None, "scheme": "legendre", "solver": "auto", "compiled": "auto", **options}
    unknown = set(opts) - {"K", "degree", "scheme", "solver", "compiled", "electrical"}
    if unknown:
        raise InputError(f"robust minimum time: unknown option(s) {sorted(unknown)}")
    search: list[dict] = []
    accepted: dict[float, SlewResult] = {}          # T -> its slew, within imax on the scene, with its band checks

    lo = times["rigid_bound"]
    hi = times.get("ei_shaped_bang_bang", lo * 1.25)
    # one mesh, optimisation scene and set of samples for every T (those of the bracket's first upper end; shorter
    # slews are resolved finer): every solve is then the same NLP, built once, its point blocks compiled where a
    # compiler is
    K, degree, _ = _mesh(scene, hi, opts["K"], opts["degree"], opts["scheme"], True, MAX_K)
    compiled = compiler() is not None if opts["compiled"] == "auto" else opts["compiled"]
    base = _prepare(scene, SlewRequest(hi, theta_T, vmax, imax), band, K, electrical=opts.get("electrical", "auto"),
                    scheme=opts["scheme"], hold="linear", worst_case=True, compiled=compiled, weights=None,
                    solver=opts["solver"], solver_options=None, time_cap=None, raise_infeasible=False)

    def on_scene(slew: _Slew, done: _Refined) -> SlewResult:
        """The unverified result with the scene's simulation alone: what ``_within_current_limit`` reads."""
        res = _result(slew, done, [], verify_result=False)
        return dataclasses.replace(res, verification={"same": verify(scene, res.signal, res.T, theta_T)})

    def at(T: float) -> _Slew:
        return dataclasses.replace(base, request=dataclasses.replace(base.request, T=T))

    def attempt(T: float) -> bool:
        slew = at(T)
        start = accepted[min(accepted, key=lambda t: abs(t - T))].collocation if accepted else None
        try:
            done = _refined_solve(slew, [(K, degree)], False, MAX_K, start=start)
        except (NLPInfeasible, SolverFailed) as exc:
            search.append({"T": T, "acceptable": False, "worst_residual": None, "status": str(exc)})
            log.info(f"robust minimum time: T = {T:.4g} s: no slew ({exc})")
            return False
        res = _within_current_limit(on_scene(slew, done), _resolver(slew, MAX_K, on_scene))
        band_check = check_band(scene, res.signal, T, theta_T, band)
        same, hifi = band_check["same"], band_check["high_fidelity"]
        within = not exceeds(res.verification["same"].peak_current, imax)
        ok = max(same.worst, hifi.worst) <= residual_max and within
        search.append({"T": T, "acceptable": ok, "worst_residual": same.worst,
                       "worst_residual_high_fidelity": hifi.worst, "status": res.status,
                       **({} if within else {"note": res.note})})
        log.info(f"robust minimum time: T = {T:.4g} s leaves {same.worst:.3g} m over the band, {hifi.worst:.3g} m "
                 f"on the high-fidelity scene ({'within' if ok else 'above'} {residual_max:.3g} m"
                 f"{'' if within else ', breaks imax'})")
        if ok:
            accepted[T] = dataclasses.replace(res, band_check=band_check)
        return ok

    def verified(T: float) -> SlewResult | None:
        """The acceptable slew at T verified as any slew (and kept within imax on the high-fidelity scene), or
        None when that verification finds it beyond the limits or above residual_max on either band check."""
        summary = {"T": T, **times, "residual_max": residual_max, "search": search}
        slew = at(T)
        res = verify_slew(dataclasses.replace(accepted[T], minimum_time=summary), accepted[T].band_check)
        res = _within_current_limit(res, lambda nlp_imax, prev: dataclasses.replace(
            _resolver(slew, MAX_K)(nlp_imax, prev), minimum_time=summary))
        if res.within_limits is not False and max(c.worst for c in res.band_check.values()) <= residual_max:
            return res
        search.append({"T": T, "acceptable": False, "worst_residual": res.band_check["same"].worst,
                       "worst_residual_high_fidelity": res.band_check["high_fidelity"].worst, "status": res.status,
                       "note": "verified: " + (res.note or "beyond the limits")})
        return None

    bound = lo
    for _ in range(MINIMUM_TIME_WIDENINGS + 1):
        for _ in range(MINIMUM_TIME_WIDENINGS + 1):
            if hi in accepted or attempt(hi):
                break
            lo, hi = hi, bound + 2.0 * (hi - bound)
        else:
            break
        while hi - lo > MINIMUM_TIME_RTOL * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if attempt(mid) else (mid, hi)
        res = verified(hi)
        if res is not None:
            return res
        del accepted[hi]                       # not acceptable after all: search above it
        lo, hi = hi, min((t for t in accepted if t > hi), default=bound + 2.0 * (hi - bound))
    raise InfeasibleSlew(f"robust minimum time: no slew up to {lo:.4g} s leaves at most {residual_max:.3g} m over "
                         f"the band {band} within the limits (search: {[round(s['T'], 4) for s in search]} s)")
