"""The result of an optimal slew (``SlewResult``, frozen) and the verification step that completes it
(``verify_slew``): re-simulation on the scene and on its high-fidelity version, judged by the verdicts."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np

from model.scene import Scene
from model.simulate import DriveSignal
from ocp.bands import BandCheck, band_points, check_points
from ocp.collocation import CollocationSolution
from ocp.inverse import rigid_design
from ocp.parallel import fork_map
from ocp.profiles import make_profile
from ocp.verify import Verdict, collocation_mismatch, high_fidelity, verify

log = logging.getLogger(__name__)
"""Progress of the verification (INFO): ``flexarm slew`` shows it on stderr with the elapsed time."""

BAND_POINTS, BAND_RANDOM_POINTS = 41, 200
"""A robust slew is checked on the scene at BAND_POINTS evenly spaced values of each field of its band (the other
fields nominal) and, with several fields, at BAND_RANDOM_POINTS random points of the whole band."""
HIFI_BAND_POINTS = 5
"""... and on the high-fidelity scene at HIFI_BAND_POINTS values a field (and as many random points): a 6-mode
exact-shortening simulation costs ~30 s in CasADi's virtual machine, 40x the scene's."""


@dataclass(frozen=True, eq=False)
class SlewResult:
    """An optimal slew and its verification (frozen: ``verify_slew`` returns the verified copy).

    signal: the drive (exactly the transcribed input); solver, status, iterations, solve_time_s (of the final
    NLP solve; total_solve_time_s over refinements); objective (-); collocation: the CollocationSolution;
    K, degree, scheme, hold; optimisation_scene: the scene the NLP was built on (inductance per
    ``electrical``); verification: {"same": Verification, "high_fidelity": Verification} or {} (not verified);
    rigid_residual: the rigid cycloidal design's residual amplitude [m] on the same and the high-fidelity
    scene (rigid_verification: its Verifications, rigid_signal: its drive); mismatch: collocation-vs-simulation
    differences at the knots; refinements: (K, E_col, E_sim) per solve; note: fallbacks and choices made;
    robust: the {field: (lo, hi)} band of a robust slew or None; robust_samples: its optimisation samples'
    values of the band's fields ({field: value} each, the nominal first) and robust_modes the modes they were
    modelled on ("own", or "nominal": ``ocp.slew_setup.sample_models``);
    mesh_resolved: False when the mesh refinement stopped at its limits with the re-simulation still disagreeing;
    band_check: a robust slew's dense check of its band, {"same": BandCheck, "high_fidelity": BandCheck};
    minimum_time: a minimum-time slew's times [s] (``ocp.slew.verified_minimum_time``), None otherwise.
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
    robust_samples: tuple = ()
    robust_modes: str | None = None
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
        out = {"within_limits": self.within_limits, "limit_check": self.limit_check(), "solver": self.solver,
               "status": self.status, "iterations": self.iterations,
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
        if self.robust:
            out["robust_samples"] = {"count": len(self.robust_samples), "modes": self.robust_modes,
                                     "values": list(self.robust_samples)}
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


def check_band(scene: Scene, signal: DriveSignal, T: float, theta_T: float, band: dict) -> dict:
    """A robust slew's dense checks of its ``band`` ({field: (lo, hi)}): {"same": the scene's (BAND_POINTS a
    field; for several fields also BAND_RANDOM_POINTS random points), "high_fidelity": the high-fidelity scene's
    (HIFI_BAND_POINTS a field, and as many random points)} (``ocp.bands.BandCheck`` each). Made in parallel in
    pieces of a field's count of points (the high-fidelity ones first, the longer), so that both cores stay busy
    where the points are many structures (a payload or root band: em-Ke0.2's three fields, 232 -> 133 s)."""
    random = BAND_RANDOM_POINTS if len(band) > 1 else 0
    checks = {"high_fidelity": (HIFI_BAND_POINTS, HIFI_BAND_POINTS if random else 0),
              "same": (BAND_POINTS, random)}
    values = {kind: band_points(scene, band, points, extra) for kind, (points, extra) in checks.items()}
    pieces = [(kind, slice(start, start + checks[kind][0]))
              for kind in checks for start in range(0, len(values[kind]), checks[kind][0])]
    parts = fork_map(lambda piece: check_points(scene, signal, T, theta_T, band, values[piece[0]][piece[1]],
                                                high_fidelity_check=piece[0] == "high_fidelity").residual, pieces)
    residual = {kind: np.concatenate([r for (k, _), r in zip(pieces, parts) if k == kind]) for kind in checks}
    return {kind: BandCheck(tuple(band), values[kind], residual[kind], kind) for kind in ("same", "high_fidelity")}


def verify_slew(res: SlewResult, band_check: dict | None = None) -> SlewResult:
    """``res`` verified: the optimal and the rigid cycloidal design (the reference of the residual fractions) on
    the scene and on its high-fidelity version, the collocation-vs-simulation mismatch on the optimisation scene,
    and a robust slew's dense check of its band (``band_check``: that check, already made of ``res.signal``, as
    {"same": BandCheck, "high_fidelity": BandCheck})."""
    scene, T, th = res.scene, res.T, res.theta_T
    hifi = high_fidelity(scene)
    rigid = rigid_design(scene, make_profile("cycloidal", th, T)).signal
    log.info(f"verifying the optimal and the rigid design on {scene.name} and on {hifi.name} "
             f"({hifi.model.modes} modes, {hifi.model.shortening} shortening)")
    runs = [(s, signal) for signal in (res.signal, rigid) for s in (scene, hifi)]
    opt_same, opt_hifi, rigid_same, rigid_hifi = fork_map(lambda run: verify(run[0], run[1], T, th), runs)
    verification = {"same": opt_same, "high_fidelity": opt_hifi}
    rigid_verification = {"same": rigid_same, "high_fidelity": rigid_hifi}
    mismatch = collocation_mismatch(res.optimisation_scene, res.signal, res.collocation.t, res.collocation.x[0])
    if band_check is None:
        band_check = {}
    elif set(band_check) != {"same", "high_fidelity"}:
        raise ValueError(f"band_check: needs the keys same and high_fidelity, not {sorted(band_check)}")
    if res.robust and not band_check:
        log.info(f"checking the robust slew over its band ({BAND_POINTS} points a field, {HIFI_BAND_POINTS} on "
                 "the high-fidelity scene)")
        band_check = check_band(scene, res.signal, T, th, res.robust)
    return dataclasses.replace(
        res, verification=verification, rigid_signal=rigid, rigid_verification=rigid_verification,
        rigid_residual={k: v.metrics.residual_amplitude for k, v in rigid_verification.items()}, mismatch=mismatch,
        band_check=band_check)
