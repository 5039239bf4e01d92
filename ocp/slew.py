"""Optimal rest-to-rest slews by direct collocation (``ocp.collocation``), verified by forward simulation.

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

Also here: robust slews (one input, parameter samples across a band: mean or
worst residual energy, then a dense check of the band), and minimum-time slews (robust too).
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from model.analysis import coupled_frequencies, drive_modes
from model.dynamics import build_model
from model.errors import FlexarmError, InfeasibleSlew, InputError, SolverFailed
from model.scene import Scene
from model.simulate import DriveSignal, simulate
from ocp.collocation import CollocationSolution, Options, intervals_for, transcribe
from ocp.baselines import shaper_tuning
from ocp.inverse import resolve_limits, rigid_design, round_up
from ocp.profiles import make_profile
from ocp.robust import relative_band
from ocp.shaping import make_shaper
from ocp.verify import Verdict, collocation_mismatch, high_fidelity, verify, verify_band

log = logging.getLogger(__name__)
"""Progress of the long steps (INFO): ``flexarm slew`` shows it on stderr with the elapsed time."""

ELECTRICAL = ("auto", "keep", "eliminate")
ROBUST_POINTS = 9
"""Fewest robust samples along each field of the band, evenly spaced from its lo to its hi (``_sample_scenes``)."""
ROBUST_FREQUENCY_STEP = 0.0125
"""Largest relative step of the first drive-connected frequency between neighbouring robust samples of a field:
more samples for a field whose band moves the mode more (em-Ke0.2, EI +-10 %: steps of 2.5 % of EI, 1.25 % of
the frequency, kept the band below ZVD between the samples; 5 % steps left 1.8 x ZVD there)."""
MAX_ROBUST_POINTS = 33
"""Most robust samples a field (EI x 0.64..1.44, the first frequency +-20 %, takes 33)."""
MAX_K = 400
"""Most collocation intervals of the default mesh and its refinement; beyond, the degree is raised (DEGREES)."""
DEGREES = (3, 4, 5)
"""Collocation degrees of the default mesh and its refinement, lowest first."""
BAND_POINTS, BAND_RANDOM_POINTS = 41, 200
"""A robust slew is checked on the scene at BAND_POINTS evenly spaced values of each field of its band (the other
fields nominal) and, with several fields, at BAND_RANDOM_POINTS random points of the whole band."""
HIFI_BAND_POINTS = 5
"""... and on the high-fidelity scene at HIFI_BAND_POINTS values a field (and as many random points): a 6-mode
exact-shortening simulation costs ~30 s in CasADi's virtual machine, 40x the scene's."""
REFINE_TOL = 1e-4
"""Refine the mesh while the re-simulated vibration energy at T is above this fraction of the rigid design's
(an amplitude of 1 % of the rigid residual), and above 4 x what the collocation promised."""
DEFAULT_WEIGHTS = {"vib": 1.0, "smooth": 1e-6, "kink": 1e-7, "copper": 0.0, "time": 1.0}
"""Objective weights (see ocp.collocation): vibration energy at T over E_ref (the rigid design's peak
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


@dataclass(eq=False)
class SlewResult:
    """An optimal slew and its verification.

    signal: the drive (exactly the transcribed input); solver, status, iterations, solve_time_s (of the final
    NLP solve; total_solve_time_s over refinements); objective (-); collocation: the CollocationSolution;
    K, degree, scheme, hold; optimisation_scene: the scene the NLP was built on (inductance per
    ``electrical``); verification: {"same": Verification, "high_fidelity": Verification} or {};
    rigid_residual: the rigid cycloidal design's residual amplitude [m] on the same and the high-fidelity
    scene (rigid_verification: its Verifications, rigid_signal: its drive); mismatch: collocation-vs-simulation differences at the knots; refinements: (K, E_col, E_sim)
    per solve; note: fallbacks and choices made; robust: the {field: (lo, hi)} band of a robust slew or None;
    mesh_resolved: False when the mesh refinement stopped at its limits with the re-simulation still disagreeing;
    band_check: a robust slew's dense check of its band, {"same": BandCheck, "high_fidelity": BandCheck};
    minimum_time: a minimum-time slew's times [s] (``verified_minimum_time``), None otherwise.
    """

    scene: Scene
    theta_T: float
    T: float
    signal: DriveSignal
    solver: str
    status: str
    iterations: int
    solve_time_s: float
    total_solve_time_s: float
    objective: float
    collocation: CollocationSolution
    K: int
    degree: int
    scheme: str
    hold: str
    optimisation_scene: Scene
    electrical: str
    vmax: float | None
    imax: float | None
    verification: dict = field(default_factory=dict)
    rigid_residual: dict = field(default_factory=dict)
    rigid_verification: dict = field(default_factory=dict)
    rigid_signal: DriveSignal | None = None
    mismatch: dict = field(default_factory=dict)
    refinements: list = field(default_factory=list)
    note: str = ""
    robust: dict | None = None
    mesh_resolved: bool = True
    band_check: dict = field(default_factory=dict)
    minimum_time: dict | None = None

    def residual_fraction(self, which: str = "same") -> float | None:
        """Residual amplitude as a fraction of the rigid design's on the same / high-fidelity scene."""
        v, r = self.verification.get(which), self.rigid_residual.get(which)
        if v is None or not r:
            return None
        return v.metrics.residual_amplitude / r

    def limit_check(self, rtol: float = 1e-6) -> dict:
        """Limits at every collocation point and knot of the transcription (tolerance ``rtol`` of the limit:
        what the NLP promised) and, under "simulation", the verdict's on the re-simulated signals
        (``ocp.verify.Verification.limit_verdict``: the one meaning of within limits)."""
        c = self.collocation
        u_pk = float(max(np.max(np.abs(c.u_knots)), np.max(np.abs(c.u_colloc))))
        i_pk = _nanmax(c.current_colloc, c.current_knots)
        ok_c = (self.vmax is None or u_pk <= self.vmax * (1 + rtol)) and (
            self.imax is None or i_pk is None or i_pk <= self.imax * (1 + rtol))
        out = {"collocation": bool(ok_c), "collocation_peak_input": u_pk, "collocation_peak_current": i_pk}
        v = self.verification.get("same")
        if v is not None:
            out["simulation"] = v.limit_verdict(self.vmax, self.imax).within_limits
        return out

    @property
    def within_limits(self) -> bool | None:
        """The re-simulated signals on the scene stay within the limits (None before verification)."""
        v = self.verification.get("same")
        return None if v is None else v.limit_verdict(self.vmax, self.imax).within_limits

    @property
    def verdicts(self) -> dict[str, Verdict]:
        """{"same": Verdict, "high_fidelity": Verdict} of the verifications (``ocp.verify.Verification.verdict``,
        with this request's limits and the solver's status); {} before verification."""
        return {k: v.verdict(self.vmax, self.imax, self.status) for k, v in self.verification.items()}

    @property
    def verified(self) -> bool:
        """The slew did what was asked on the scene and on the high-fidelity scene (every verdict ok)."""
        verdicts = self.verdicts
        return bool(verdicts) and all(v.ok for v in verdicts.values())

    @property
    def verdict_failure(self) -> str:
        """What failed, in one line ("" when ``verified``)."""
        if not self.verification:
            return "not verified by simulation"
        return "; ".join(f"{'high fidelity' if k == 'high_fidelity' else 'scene'}: {v.reason}"
                         for k, v in self.verdicts.items() if not v.ok)

    def to_dict(self) -> dict:
        """Scalars (for summary.json)."""
        out = {"within_limits": self.within_limits, "limit_check": self.limit_check(), "solver": self.solver, "status": self.status, "iterations": self.iterations,
               "solve_time_s": self.solve_time_s, "total_solve_time_s": self.total_solve_time_s,
               "objective": self.objective, "K": self.K, "degree": self.degree, "scheme": self.scheme,
               "hold": self.hold, "electrical": self.electrical,
               "optimisation_level": self.optimisation_scene.model.level,
               "optimisation_modes": self.optimisation_scene.model.modes,
               "optimisation_inductance": self.optimisation_scene.model.inductance,
               "T": self.T, "theta_T": self.theta_T, "vmax": self.vmax, "imax": self.imax,
               "collocation_vibration_energy": self.collocation.vibration_energy.tolist(),
               "collocation_peak_input": float(np.max(np.abs(self.collocation.u_knots))),
               "collocation_peak_current": _nanmax(self.collocation.current_colloc, self.collocation.current_knots),
               "mismatch": self.mismatch, "refinements": self.refinements, "note": self.note,
               "rigid_residual": self.rigid_residual, "robust": self.robust, "mesh_resolved": self.mesh_resolved}
        for key, v in self.verification.items():
            out[key] = v.to_dict()
            out[f"{key}_residual_fraction_of_rigid"] = self.residual_fraction(key)
        if self.band_check:
            out["band_check"] = {k: v.to_dict() for k, v in self.band_check.items()}
        if self.minimum_time is not None:
            out["minimum_time"] = self.minimum_time
        out["verified"] = self.verified
        out["verdict"] = {k: v.to_dict() for k, v in self.verdicts.items()}
        return out


def _nanmax(*arrays) -> float | None:
    vals = np.concatenate([np.abs(np.ravel(a)) for a in arrays])
    vals = vals[np.isfinite(vals)]
    return float(vals.max()) if vals.size else None


def optimisation_scene(scene: Scene, T: float, K: int, electrical: str = "auto") -> tuple[Scene, str]:
    """The scene the NLP is built on and the electrical choice made ("kept" or "eliminated")."""
    if electrical not in ELECTRICAL:
        raise InputError(f"electrical = {electrical!r}: must be one of {ELECTRICAL}")
    if scene.drive.kind != "voltage" or not scene.model.inductance:
        return scene, "none"
    tau_e = scene.motor.L_a / scene.motor.R_a
    eliminate = electrical == "eliminate" or (electrical == "auto" and tau_e < 0.02 * T / K)
    return (scene.with_model(inductance=False), "eliminated") if eliminate else (scene, "kept")


# ---- warm start and scales ------------------------------------------------------------------------------

def rigid_reference(models, theta_T: float, T: float, tr, vmax, imax):
    """Simulate the rigid cycloidal design (on the first sample's scene) on every sample model at the knot
    and collocation times; derive scales and the scaled initial guess."""
    scene = models[0].scene
    design = rigid_design(scene, make_profile("cycloidal", theta_T, T))
    K, d = tr.K, tr.d
    t_k = np.linspace(0.0, T, K + 1)
    t_c = ((np.arange(K)[:, None] + tr.tau[None, :]) * (T / K)).ravel()
    t_out = np.unique(np.r_[np.linspace(0, T, 2001), t_k, t_c])
    trajs = [simulate(m, design.signal, T, t_out=t_out, p=m.p) for m in models]
    names = models[0].state_names
    xscale = np.ones(len(names))
    X = np.vstack([tr_.x for tr_ in trajs])
    for i, n in enumerate(names):
        peak = float(np.max(np.abs(X[:, i])))
        if n == "theta":
            xscale[i] = abs(theta_T)
        elif n == "theta_dot":
            xscale[i] = abs(theta_T) / T
        elif n == "current":
            xscale[i] = imax if imax is not None else max(peak, 1e-9)
        else:
            xscale[i] = max(peak, 1e-9)
    # every modal scale at least 1e-3 of the largest one of its kind (a mode the design barely excites)
    for kind in ("q", "q_dot"):
        idx = [i for i, n in enumerate(names) if n.startswith("q") and n.endswith("_dot") == (kind == "q_dot")]
        if idx:
            top = max(xscale[idx])
            xscale[idx] = np.maximum(xscale[idx], 1e-3 * top)
    u_peak = float(np.max(np.abs(design.signal.values)))
    u_scale = vmax if vmax is not None else u_peak
    i_scale = xscale[names.index("current")] if "current" in names else (
        imax if imax is not None else (design.peak_current or 1.0))
    E = [tr_["vibration_energy"] for tr_ in trajs]
    E_ref = max(float(np.max(e)) for e in E)
    if not E_ref > 0:
        E_ref = 0.5 * scene.inertia_total * (theta_T / T) ** 2 * 1e-3
    xk = np.stack([np.array([np.interp(t_k, tr_.t, tr_.x[:, i]) for i in range(len(names))]).T / xscale
                   for tr_ in trajs])
    xc = np.stack([np.array([np.interp(t_c, tr_.t, tr_.x[:, i]) for i in range(len(names))]).T.reshape(K, d, -1)
                   / xscale for tr_ in trajs])
    if tr.opts.hold == "linear":
        u = design.signal(t_k)[:, 0] / u_scale
        u[-1] = 0.0
    else:
        u = design.signal((t_k[:-1] + t_k[1:]) / 2)[:, 0] / u_scale
    return dict(xscale=xscale, u_scale=u_scale, i_scale=i_scale, E_ref=E_ref, xk=xk, xc=xc, u=u,
                E_rigid_T=[float(np.interp(T, tr_.t, e)) for tr_, e in zip(trajs, E)])


def _guess_from_solution(tr, prev: CollocationSolution, xscale, u_scale, T):
    """Scaled guess on tr's mesh by interpolating a previous solution (states, input)."""
    K, d = tr.K, tr.d
    t_k = np.linspace(0.0, T, K + 1)
    t_c = ((np.arange(K)[:, None] + tr.tau[None, :]) * (T / K)).ravel()
    S = prev.x.shape[0]
    ts = np.r_[prev.t, prev.t_colloc.ravel()]
    order = np.argsort(ts)
    xk, xc = [], []
    for s in range(S):
        allx = np.vstack([prev.x[s], prev.x_colloc[s].reshape(-1, prev.x.shape[2])])[order]
        tt = ts[order]
        xk.append(np.array([np.interp(t_k, tt, allx[:, i]) for i in range(allx.shape[1])]).T / xscale)
        xc.append(np.array([np.interp(t_c, tt, allx[:, i]) for i in range(allx.shape[1])]).T.reshape(K, d, -1)
                  / xscale)
    if tr.opts.hold == "linear":
        u = prev.signal(t_k)[:, 0] / u_scale
    else:
        u = prev.signal((t_k[:-1] + t_k[1:]) / 2)[:, 0] / u_scale
    return tr.pack_guess(np.stack(xk), np.stack(xc), u)


# ---- the optimal slew -----------------------------------------------------------------------------------

def robust_band(scene: Scene, robust: dict | None) -> dict[str, tuple[float, float]]:
    """The band of a robust slew as {dotted scene field: (lo, hi)} absolute values (SI units), lo < hi.

    ``robust`` maps fields to (lo, hi) absolute values, or to a fraction f: nominal x (1 -+ f), or 0..f where the
    nominal is 0 (e.g. payload.mass on a scene without payload). A field that is infinite at nominal (a clamped
    root's K_e) or a value the scene rejects is an InputError naming the field."""
    band = {}
    for name, spec in (robust or {}).items():
        table, _, key = name.partition(".")
        try:
            nominal = getattr(getattr(scene, table), key)
        except AttributeError:
            raise InputError(f"robust {name} = {spec!r}: unknown scene field") from None
        if isinstance(nominal, bool) or not isinstance(nominal, (int, float)):
            raise InputError(f"robust {name} = {spec!r}: not a numeric physics field")
        if not math.isfinite(nominal):
            raise InputError(f"robust {name} = {spec!r}: the nominal value is {nominal}: nothing to vary")
        if isinstance(spec, (tuple, list)) and len(spec) == 2:
            lo, hi = float(spec[0]), float(spec[1])
        elif isinstance(spec, (int, float)) and not isinstance(spec, bool) and 0 < spec:
            lo, hi = relative_band(nominal, spec)
        else:
            raise InputError(f"robust {name} = {spec!r}: must be a fraction > 0 or a range (lo, hi)")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InputError(f"robust {name} = {spec!r}: the band needs finite lo < hi")
        for value in (lo, hi):
            try:
                scene.replace(name, value)
            except FlexarmError as exc:
                raise InputError(f"robust {name} = {spec!r}: {exc}") from None
        band[name] = (lo, hi)
    return band


def _sample_scenes(scene: Scene, band: dict[str, tuple[float, float]]) -> list[Scene]:
    """The nominal scene first; then, along each field of the ``band`` ({field: (lo, hi)}, see ``robust_band``),
    ``robust_points`` evenly spaced values from lo to hi (the other fields nominal; a value equal to the nominal
    is skipped); then, for two or more fields, the corners of the band. The samples thus grow with the number of
    fields, not as a grid.

    Sparser samples left the band between them unprotected (em-Ke0.2, EI +-10 %, worst residual against ZVD's
    at the same EI): {0.9, 1, 1.1} left 0.80 mm at EI x 0.95 (15 x ZVD); steps of 5 % left 40 um at x 0.925
    (1.8 x ZVD); steps of 2.5 % stay below ZVD everywhere (tests/test_slew.py checks 41 points of the band)."""
    out = [scene]
    for name, (lo, hi) in band.items():
        table, _, key = name.partition(".")
        nominal = getattr(getattr(scene, table), key)
        out += [scene.replace(name, float(v)) for v in np.linspace(lo, hi, robust_points(scene, name, lo, hi))
                if not math.isclose(v, nominal, rel_tol=1e-12, abs_tol=0.0)]
    if len(band) > 1:
        for corner in itertools.product(*[[(n, lo), (n, hi)] for n, (lo, hi) in band.items()]):
            s = scene
            for name, value in corner:
                s = s.replace(name, value)
            out.append(s)
    return out


def robust_points(scene: Scene, name: str, lo: float, hi: float) -> int:
    """Samples along one field of a band: enough that the first drive-connected frequency moves by at most
    ROBUST_FREQUENCY_STEP between neighbours (ROBUST_POINTS..MAX_ROBUST_POINTS; ROBUST_POINTS for a rigid arm)."""
    if scene.model.rigid:
        return ROBUST_POINTS
    f_lo, f_hi = (drive_modes(build_model(scene.replace(name, v))).natural_frequency_hz[0] for v in (lo, hi))
    steps = math.ceil(abs(math.log(f_hi / f_lo)) / ROBUST_FREQUENCY_STEP - 1e-9)
    return int(min(max(steps + 1, ROBUST_POINTS), MAX_ROBUST_POINTS))


def optimal_slew(scene: Scene, theta_T: float, T: float, vmax: float | None = None, imax: float | None = None,
                 *, K: int | None = None, degree: int | None = None, scheme: str = "legendre",
                 hold: str = "linear", solver: str = "fatrop", weights: dict | None = None,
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
    {"arm.EI": (60.0, 90.0)} -> the nominal and the band's samples (``_sample_scenes``) share the input,
    minimising the worst (``worst_case``) or mean vibration energy. ``compiled``: the NLP's stage derivatives as
    compiled C code (True), in CasADi's virtual machine (False) or "auto" (``ocp.stagewise``). Raises
    InfeasibleSlew (with ``shortest_time``) when no input within the limits reaches theta_T at rest in T,
    SolverFailed when the solver does not converge. The result carries its verdicts (``SlewResult.verdicts``).
    """
    if not (math.isfinite(T) and T > 0 and math.isfinite(theta_T) and theta_T != 0):
        raise InputError(f"slew of {theta_T!r} rad in {T!r} s: need T > 0 and theta_T != 0")
    if scene.drive.kind == "angle":
        raise InputError("optimal slews need a voltage or torque drive")
    vmax, imax = resolve_limits(scene, vmax, imax)
    weights = {**DEFAULT_WEIGHTS, **(weights or {})}
    band = robust_band(scene, robust)
    note = []
    if K is None or degree is None:
        K_auto, degree_auto, resolved = default_mesh(scene, T, degree, scheme, modes=1 if band else 2, max_K=max_K)
        if not resolved and K is None:
            note.append(f"the first {1 if band else 2} coupled modes are not resolved by K <= {max_K} at degree "
                        f"{degree_auto} (1e-2 rad of phase)")
        K, degree = K if K is not None else K_auto, degree if degree is not None else degree_auto
    opt_scene, choice = optimisation_scene(scene, T, K, electrical)
    samples = _sample_scenes(opt_scene, band)
    rigid_min = None
    if raise_infeasible:
        log.info("optimal slew: the rigid-body minimum time under the limits (is the request feasible?)")
        rigid_min = rigid_minimum_time(scene, theta_T, vmax, imax)
        if rigid_min is not None and T < rigid_min * (1 - 1e-6):
            raise _infeasible(scene, theta_T, T, vmax, imax, rigid_min)
    history, total, prev, result_sol, mesh_resolved = [], 0.0, None, None, True
    while True:
        log.info(f"optimal slew: building the NLP (K = {K}, degree {degree}, {len(samples)} sample(s))")
        models = tuple(build_model(s) for s in samples)
        tr = transcribe(models, Options(K=K, degree=degree, scheme=scheme, hold=hold,
                                        worst_case=worst_case and len(models) > 1,
                                        state_bounds=theta_dot_max is not None or tip_max is not None,
                                        compiled=compiled))
        ref = rigid_reference(models, theta_T, T, tr, vmax, imax)
        guess = (tr.pack_guess(ref["xk"], ref["xc"], ref["u"]) if prev is None
                 else _guess_from_solution(tr, prev, ref["xscale"], ref["u_scale"], T))
        try:
            sol = tr.solve(T=T, theta_T=theta_T, ps=[m.p for m in models], xscale=ref["xscale"],
                           u_scale=ref["u_scale"], i_scale=ref["i_scale"], E_ref=ref["E_ref"], guess=guess,
                           umax=vmax, imax=imax, weights=weights, solver=solver, solver_options=solver_options,
                           time_cap=fatrop_time_cap if solver == "fatrop" else None,
                           thd_max=theta_dot_max, tip_max=tip_max)
        except SolverFailed as exc:
            if raise_infeasible and "nfeasib" in str(exc.status):
                shortest = minimum_time_slew(scene, theta_T, vmax, imax, electrical=electrical).T \
                    if prev is None else None
                raise _infeasible(scene, theta_T, T, vmax, imax, shortest) from None
            raise
        total += sol.solve_time_s
        log.info(f"optimal slew: {sol.solver} {sol.status} in {sol.iterations} iterations, {sol.solve_time_s:.2f} s")
        if sol.note:
            note.append(sol.note)
        result_sol, prev = sol, sol
        if not (verify_result and refine):
            history.append({"K": K, "degree": degree, "E_collocation": float(sol.vibration_energy.max()),
                            "E_simulated": None})
            break
        # refinement check on the optimisation model itself (the transcription's own promise)
        E_sim = _simulated_energy_at_T(models[0], sol.signal, T)
        E_col = float(sol.vibration_energy[0])
        history.append({"K": K, "degree": degree, "E_collocation": E_col, "E_simulated": E_sim})
        if E_sim <= max(4.0 * E_col, REFINE_TOL * ref["E_rigid_T"][0]):
            break
        why = (f"K = {K}, degree {degree}: simulated E(T) {E_sim:.3g} J > 4 x collocation {E_col:.3g} J and "
               f"{REFINE_TOL:g} x the rigid design's")
        if 2 * K <= max_K:
            K *= 2
        elif degree < max(DEGREES):
            degree += 1
        else:
            mesh_resolved = False
            note.append(f"{why}; refinement stopped at max_K = {max_K} and degree {degree}: the mesh is "
                        "under-resolved")
            break
        note.append(f"{why}; refined to K = {K}, degree {degree}")
    res = SlewResult(scene, theta_T, T, result_sol.signal, result_sol.solver, result_sol.status,
                     result_sol.iterations, result_sol.solve_time_s, total, result_sol.objective, result_sol, K,
                     degree, scheme, hold, opt_scene, choice, vmax, imax, refinements=history,
                     note="; ".join(note), robust=band or None, mesh_resolved=mesh_resolved)
    if verify_result:
        _verify_into(res)
    return res


def default_mesh(scene: Scene, T: float, degree: int | None = None, scheme: str = "legendre", modes: int = 2,
                 max_K: int = MAX_K) -> tuple[int, int, bool]:
    """(K, degree, resolved): the default mesh of a slew of T [s]: the first ``modes`` coupled modes of the
    scene's model resolved to 1e-2 rad of accumulated phase error (``ocp.collocation.intervals_for``) by the
    fewest intervals (60..max_K) at the lowest degree of DEGREES (or the given ``degree``) that can; K = max_K
    at the highest degree tried and resolved False when none can (the default scene's 48 Hz second mode over
    4 s needs degree 5 at K = 400: at degree 3 it would take ~3000 intervals). 60 intervals for a rigid model.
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


def _simulated_energy_at_T(model, signal: DriveSignal, T: float) -> float:
    traj = simulate(model, signal, T, t_out=np.array([0.0, T]))
    return float(traj["vibration_energy"][-1])


def _verify_into(res: SlewResult) -> None:
    """Verify the optimal and the rigid cycloidal design (the reference of the residual fractions) on the scene
    and on its high-fidelity version; the collocation-vs-simulation mismatch on the optimisation scene."""
    scene, T, th = res.scene, res.T, res.theta_T
    hifi = high_fidelity(scene)
    rigid = rigid_design(scene, make_profile("cycloidal", th, T)).signal
    log.info(f"verifying the optimal and the rigid design on {scene.name} and on {hifi.name} "
             f"({hifi.model.modes} modes, {hifi.model.shortening} shortening)")
    res.verification = {"same": verify(scene, res.signal, T, th), "high_fidelity": verify(hifi, res.signal, T, th)}
    res.rigid_signal = rigid
    res.rigid_verification = {"same": verify(scene, rigid, T, th), "high_fidelity": verify(hifi, rigid, T, th)}
    res.rigid_residual = {k: v.metrics.residual_amplitude for k, v in res.rigid_verification.items()}
    res.mismatch = collocation_mismatch(res.optimisation_scene, res.signal, res.collocation.t,
                                        res.collocation.x[0])
    if res.robust:
        log.info(f"checking the robust slew over its band ({BAND_POINTS} points a field, {HIFI_BAND_POINTS} on "
                 "the high-fidelity scene)")
        several = len(res.robust) > 1
        res.band_check = {
            "same": verify_band(scene, res.signal, T, th, res.robust, BAND_POINTS,
                                BAND_RANDOM_POINTS if several else 0),
            "high_fidelity": verify_band(scene, res.signal, T, th, res.robust, HIFI_BAND_POINTS,
                                         HIFI_BAND_POINTS if several else 0, high_fidelity_check=True)}


def _infeasible(scene, theta_T, T, vmax, imax, shortest) -> InfeasibleSlew:
    lim = ", ".join(s for s in (f"vmax {vmax:g} {'V' if scene.drive.kind == 'voltage' else 'N m'}"
                                if vmax is not None else "", f"imax {imax:g} A" if imax is not None else "") if s)
    msg = (f"no slew of {math.degrees(theta_T):g} deg in {T:g} s on {scene.name} stays within {lim or 'the limits'}")
    if shortest is not None:
        msg += f"; the shortest feasible time found is {round_up(shortest):g} s"
    return InfeasibleSlew(msg, shortest)


# ---- minimum time ---------------------------------------------------------------------------------------

@dataclass(eq=False)
class MinimumTime:
    """A minimum-time slew: T [s], the collocation solution and its signal, solver stats."""

    T: float
    solution: CollocationSolution
    scene: Scene

    @property
    def signal(self) -> DriveSignal:
        return self.solution.signal


_RIGID_MIN_CACHE: dict = {}


def rigid_minimum_time(scene: Scene, theta_T: float, vmax, imax, K: int = 400) -> float | None:
    """Rigid-body minimum slew time [s] under the limits (collocation on the RIGID model); None without limits.

    It converges as 1/K from above (the piecewise-linear voltage ramps the current up, over and down within an
    interval each): em-Ke0.2, pi/4 at 24 V / 10 A: 1.777 s at K = 60, 1.746 (120), 1.730 (240), 1.7246 (400),
    against 1.7159 s for the exact current-limited bang-bang (the voltage limit does not bind there)."""
    if vmax is None and imax is None:
        return None
    key = (scene, theta_T, vmax, imax, K)
    if key not in _RIGID_MIN_CACHE:
        rigid = scene.with_model(rigid=True)
        _RIGID_MIN_CACHE[key] = minimum_time_slew(rigid, theta_T, vmax, imax, K=K, degree=3, scheme="radau",
                                                  solver="ipopt", electrical="keep", zero_vibration=False).T
    return _RIGID_MIN_CACHE[key]


def minimum_time_slew(scene: Scene, theta_T: float, vmax, imax, *, K: int | None = None, degree: int = 3,
                      scheme: str = "legendre", electrical: str = "auto", zero_vibration: bool = True,
                      T_guess: float | None = None, solver: str = "fatrop", robust: dict | None = None,
                      compiled: bool | str = "auto") -> MinimumTime:
    """The shortest T [s] reaching theta_T at rest under |V| <= vmax, |i| <= imax, with (zero_vibration) the
    vibration energy at T driven to zero (weight 1e4 on E(T)/E_ref). K default: ``default_intervals`` at the
    cycloidal shortest time (the first mode alone was not enough: em-Ke0.2 at 24 V / 10 A reached T = 1.76 s
    with 93 um re-simulated but 1.7 mm on the high-fidelity scene). ``robust`` as in ``optimal_slew``: the samples
    share the input and T, and the worst one's vibration energy is driven to zero. ``compiled`` as in
    ``optimal_slew``. Verify the result (``ocp.verify.verify``, or ``verified_minimum_time``)."""
    vmax, imax = resolve_limits(scene, vmax, imax)
    if vmax is None and imax is None:
        raise InputError("a minimum-time slew needs vmax or imax")
    if T_guess is None:
        T_guess = _cycloidal_shortest(scene, theta_T, vmax, imax)
    if K is None:
        K = default_intervals(scene, T_guess, degree, scheme)
    opt_scene, _ = optimisation_scene(scene, T_guess, K, electrical)
    models = tuple(build_model(s) for s in _sample_scenes(opt_scene, robust_band(scene, robust)))
    log.info(f"minimum-time slew: building the NLP (K = {K}, degree {degree}, {len(models)} sample(s))")
    tr = transcribe(models, Options(K=K, degree=degree, scheme=scheme, hold="linear", free_time=True,
                                    worst_case=len(models) > 1, compiled=compiled))
    ref = rigid_reference(models, theta_T, T_guess, tr, vmax, imax)
    guess = tr.pack_guess(ref["xk"], ref["xc"], ref["u"], T_guess=1.0)
    w = {"vib": 1e4 if zero_vibration else 0.0, "smooth": 1e-6, "copper": 0.0, "time": 1.0}
    sol = tr.solve(T=T_guess, theta_T=theta_T, ps=[m.p for m in models], xscale=ref["xscale"],
                   u_scale=ref["u_scale"], i_scale=ref["i_scale"], E_ref=ref["E_ref"], guess=guess, umax=vmax,
                   imax=imax, weights=w, solver=solver, T_bounds=(0.05, 2.0))
    log.info(f"minimum-time slew: T = {sol.T:.4g} s ({sol.solver} {sol.status}, {sol.iterations} iterations)")
    return MinimumTime(sol.T, sol, scene)


def verified_minimum_time(scene: Scene, theta_T: float, vmax=None, imax=None, *, robust: dict | None = None,
                          **options) -> SlewResult:
    """The minimum-time slew (``minimum_time_slew``, ``options`` passed on) as a verified SlewResult, its T the
    slew time; ``minimum_time`` in its summary: T [s], the rigid-body bound under the same limits
    (``rigid_minimum_time``) and what a shaper user would do, the rigid bang-bang passed through the ZVD and
    EI shapers tuned to the drive-connected mode (the bound plus each shaper's duration [s])."""
    vmax, imax = resolve_limits(scene, vmax, imax)
    band = robust_band(scene, robust)
    mt = minimum_time_slew(scene, theta_T, vmax, imax, robust=band, **options)
    sol = mt.solution
    K = sol.t.size - 1
    degree = sol.x_colloc.shape[2]
    opt_scene, choice = optimisation_scene(scene, mt.T, K, options.get("electrical", "auto"))
    res = SlewResult(scene, theta_T, mt.T, sol.signal, sol.solver, sol.status, sol.iterations, sol.solve_time_s,
                     sol.solve_time_s, sol.objective, sol, K, degree, options.get("scheme", "legendre"), "linear",
                     opt_scene, choice, vmax, imax, note=sol.note, robust=band or None)
    bound = rigid_minimum_time(scene, theta_T, vmax, imax)
    times = {"T": mt.T, "rigid_bound": bound}
    if not scene.model.rigid and bound is not None:
        f, zeta = shaper_tuning(scene)
        for name in ("zvd", "ei"):
            times[f"{name}_shaped_bang_bang"] = bound + make_shaper(name, f, zeta).duration
    res.minimum_time = times
    _verify_into(res)
    return res


def _cycloidal_shortest(scene, theta_T, vmax, imax) -> float:
    from ocp.inverse import shortest_feasible_time
    vm = vmax if scene.drive.kind == "voltage" else None
    if scene.drive.kind != "voltage":
        # torque drive: peak torque of the cycloidal profile = J 2 pi theta_T / T^2 (B = 0 term small)
        J = scene.inertia_total
        return math.sqrt(J * 2 * math.pi * abs(theta_T) / vmax)
    return shortest_feasible_time(scene, "cycloidal", theta_T, vm, imax)
