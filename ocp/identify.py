"""Identification of a scene's physics parameters from measured signals: weighted least squares over the trajectory.

``identify(scene, data, fields)`` fits dotted scene fields (``FITTABLE``, ``ocp.identify_fields``) so that the
scene's own model, simulated under the measured drive, reproduces the measured columns (``MEASURED_COLUMNS`` of
``ocp.measurements``, any subset).

Method (single shooting, Gauss-Newton). Every residual is a CVODES simulation of the fitted model from rest under
the measured drive, sampled at the measurement times, and the Jacobian is by forward differences of whole
simulations (``ocp.identify_residuals``, which says why). A Levenberg-Marquardt-damped Gauss-Newton within the
bounds (``_gauss_newton``) minimises sum_c sum_k ((y_c,k(z) - m_c,k) / sigma_c)^2 over z = log(value / scale)
(or value / scale for fields that may be 0), started from the spectrum (``ocp.identify_start``: single shooting
is non-convex in the frequencies). Cost: (1 + n_fields) simulations per iteration, plus 2 n_fields for the final
central-difference Jacobian (COV_STEP) and one of the scene's own model.

Statistics. The noise sigma_c per column is first estimated from the data alone (second differences: white noise
of std s gives std sqrt(6) s, a smooth 1 kHz signal almost none; ``noise_estimate``), then replaced by the
residual RMS at the optimum and the fit continued with those weights. The covariance of the values has two parts:
- statistical: (J^T W J)^-1, W = diag(1/sigma_c^2), from the central-difference Jacobian at the optimum, or the
  Newey-West sandwich over two first-mode periods where that is larger (``ocp.identify_stats.covariance``);
- truncation: the fitted model has fewer modes (DEFAULT_FIT_MODES) than the scene it writes; one Gauss-Newton
  step of the scene's own model from the optimum (one simulation, same J) gives the shift delta of the
  optimum. The values reported are the optimum + delta (the scene's model's values) and delta delta^T is added
  to the covariance (a known direction, conservatively the whole shift). On em-Ke0.2 data from the 6-mode exact
  model the 2-mode fit is 0.16 % off in EI, the corrected value 0.02 %, the statistical std alone 0.04 %.
ci95 = value -+ 1.96 std (linearised). A field is *not identifiable* when the data hardly constrain it or when
J^T W J is singular in its direction (``ocp.identify_stats.identifiability``); ``status`` says which, naming a
correlated partner.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from model.analysis import first_frequency_hz
from model.errors import InputError, SceneError
from model.scene import Scene
from model.simulate import DRIVE_COLUMNS, Trajectory
from ocp.identify_fields import FitField, parse_fields
from ocp.identify_residuals import FitProblem, SimulationFailed
from ocp.identify_start import band_peak, spectral_start, vibration_window
from ocp.identify_stats import HAC_PERIODS, covariance, f1_with_std, identifiability
from ocp.measurements import Measurements, noise_estimate

DEFAULT_FIT_MODES = 2
"""Assumed modes of the fitted model (at most the scene's): the data's higher modes carry little energy, and each
mode more costs ~2x per simulation (em-Ke0.2, 6 s: 0.5 s with 2 modes, 2.0 s with 3)."""
COV_STEP = 1e-3             # central-difference step of the covariance Jacobian: FD noise of CVODES at rtol 1e-8 is
                            # ~1e-7/1e-3 (measured 0.5 % on EI and 0.15 % on K_e against rtol 1e-12)
STEP_TOL = 0.2             # Gauss-Newton stops when a step is below this fraction of every field's std
COST_TOL = 1e-10            # ... or the cost decreases by less than this fraction
XTOL = 1e-6                 # ... or the step is below this (relative): the integration's accuracy (rtol 1e-8)
                            # floors the cost there, and noiseless data would iterate on that floor
MAX_REJECTIONS = 6          # rejected (damped more) trial steps before the pass gives up
Z95 = 1.959963984540054     # two-sided 95 % quantile of the normal distribution


@dataclass(frozen=True, eq=False)
class Identification:
    """The result of ``identify``.

    scene: the initial scene with the fitted values; fields: the FitFields; start: where the least squares began
    (EI from the spectrum) (nf,); value, std (nf,) [field units] (std inf in a null direction); correlation
    (nf, nf); sigma, rms_residual: {column: estimated noise std / residual RMS at the optimum} [column units];
    identifiable: {field: bool}; status: "ok", or why not; iterations: Jacobian evaluations (Gauss-Newton
    steps); simulations: residual evaluations; f1_hz, f1_std_hz: first coupled frequency of ``scene`` and its
    std (delta method); f1_from_current_hz: the spectral first-mode frequency of the measured current (None
    without a current column); fit_modes: modes of the fitted model; trajectory: the fitted model re-simulated
    at the measurement times; wall_time_s.
    """

    scene: Scene
    fields: tuple[FitField, ...]
    start: np.ndarray
    value: np.ndarray
    std: np.ndarray
    correlation: np.ndarray
    sigma: dict
    rms_residual: dict
    identifiable: dict
    status: str
    iterations: int
    simulations: int
    f1_hz: float | None
    f1_std_hz: float | None
    f1_from_current_hz: float | None
    fit_modes: int
    trajectory: Trajectory
    wall_time_s: float
    message: str = ""

    @property
    def ci95(self) -> np.ndarray:
        """The 95 % intervals (nf, 2) [field units]: value -+ 1.96 std."""
        return np.column_stack([self.value - Z95 * self.std, self.value + Z95 * self.std])

    @property
    def robust_band(self) -> str:
        """The 95 % intervals of the identifiable nonzero fields as factor ranges of the identified values, e.g.
        "arm.EI=0.97:1.03,root.K_e=0.9:1.1" (the form ``flexarm slew --robust`` takes)."""
        parts = []
        for f, v, (lo, hi) in zip(self.fields, self.value, self.ci95):
            if self.identifiable[f.name] and v != 0:
                a, b = sorted((lo / v, hi / v))
                digits = min(12, max(4, 2 + math.ceil(-math.log10(max(b - 1.0, 1e-12)))))
                parts.append(f"{f.name}={max(a, 0.0):.{digits}g}:{b:.{digits}g}")
        return ",".join(parts)

    def to_dict(self) -> dict:
        """The summary.json object (non-finite numbers as null)."""
        ci = self.ci95
        params = {f.name: {"initial": f.initial, "start": _num(s), "value": _num(v), "std": _num(sd),
                           "ci95": [_num(ci[k, 0]), _num(ci[k, 1])], "bounds": [f.lo, f.hi],
                           "identifiable": self.identifiable[f.name]}
                  for k, (f, s, v, sd) in enumerate(zip(self.fields, self.start, self.value, self.std))}
        names = [f.name for f in self.fields]
        return {"scene": self.scene.name, "parameters": params,
                "correlation": {a: {b: _num(self.correlation[i, j]) for j, b in enumerate(names)}
                                for i, a in enumerate(names)},
                "f1_hz": self.f1_hz, "f1_std_hz": self.f1_std_hz, "f1_from_current_hz": self.f1_from_current_hz,
                "rms_residual": self.rms_residual, "noise_sigma": self.sigma, "status": self.status,
                "message": self.message, "iterations": self.iterations, "simulations": self.simulations,
                "robust_band": self.robust_band, "fit_modes": self.fit_modes, "wall_time_s": self.wall_time_s}


def _num(x) -> float | None:
    return float(x) if np.isfinite(x) else None


def identify(scene: Scene, data: Measurements, fields: tuple[FitField, ...] | str, *,
             modes: int = DEFAULT_FIT_MODES, rtol: float = 1e-8, max_iterations: int = 30) -> Identification:
    """Fit ``fields`` (FitFields or a ``--fit`` string) of ``scene`` to ``data`` (module docstring).

    modes: assumed modes of the fitted model (capped at the scene's; the identified scene keeps its own
    fidelity); rtol: CVODES tolerance of every simulation; max_iterations: Gauss-Newton iterations per pass.
    """
    start_time = time.perf_counter()
    if isinstance(fields, str):
        fields = parse_fields(fields, scene)
    kind = scene.drive.kind
    if data.drive.names != DRIVE_COLUMNS.get(kind):
        raise InputError(f"{','.join(data.drive.names)} = (drive): the {kind}-driven scene needs "
                         f"{','.join(DRIVE_COLUMNS.get(kind, ()))}")
    if kind == "torque" and "current" in data.columns:
        raise InputError("current = (column): a torque-driven model has no current; drop the column")
    if scene.model.auto:
        raise SceneError("model.fidelity", "auto", "identification fits a fixed model: give modes and shortening")
    fit_scene = scene if scene.model.rigid else scene.with_model(modes=min(scene.model.modes, modes))
    problem = FitProblem(fit_scene, data, fields, rtol)
    problem.weights = 1.0 / np.array([max(noise_estimate(data[c]), 1e-9 * np.ptp(data[c]), 1e-300)
                                      for c in data.columns])
    z0 = np.array([f.z(f.initial) for f in fields])
    notes = []
    try:
        if {"arm.EI", "root.K_e"} & {f.name for f in fields} and not fit_scene.model.rigid:
            z0, notes = spectral_start(problem, z0)
        z, iterations, converged = z0, 0, True
        for _ in range(2):          # data-noise weights, then residual-RMS weights
            res = _gauss_newton(problem, z, max_iterations)
            z, iterations = res.x, iterations + res.iterations
            converged = converged and res.converged
            rms = _rms(problem, z)
            new = 1.0 / np.maximum(rms, 1e-300)
            change = np.max(np.abs(np.log(new / problem.weights)))
            problem.weights = new
            if len(data.columns) == 1 or change < math.log(1.25):
                break
        r = problem.residual(z)
        traj = problem.simulate(z)
        J = problem.jacobian(z, COV_STEP, central=True)
        delta = _fidelity_step(problem, scene, z, J)
    except SimulationFailed as exc:
        raise SceneError(fields[0].name, fields[0].initial, f"the fitted model could not be simulated: {exc}") \
            from None
    f1_fit = None if fit_scene.model.rigid else first_frequency_hz(problem.scene_at(z))
    lag = 0 if f1_fit is None else int(math.ceil(HAC_PERIODS / (f1_fit * float(np.median(np.diff(data.t))))))
    std_z, corr, null = covariance(J, r, len(data.columns), lag)
    if not np.any(null):        # the truncation error is one known direction: C = C_stat + delta delta^T
        C = corr * np.outer(std_z, std_z) + np.outer(delta, delta)
        std_z = np.sqrt(np.diag(C))
        corr = C / np.outer(std_z, std_z)
        z = np.clip(z + delta, [f.z(f.lo) for f in fields], [f.z(f.hi) for f in fields])
    values = problem.values(z)
    std = std_z * np.array([f.dvalue_dz(zk) for f, zk in zip(fields, z)])
    identifiable, reasons = identifiability(fields, values, std, corr, null)
    status = "ok" if not reasons else "not identifiable: " + "; ".join(reasons)
    if not converged:
        status = ("not converged" if status == "ok" else status + "; not converged")
    identified = scene
    for f, v in zip(fields, values):
        identified = identified.replace(f.name, float(v))
    identified = dataclasses.replace(identified, name=f"{scene.name}-identified")
    f1, f1_std = f1_with_std(identified, fields, values, std, corr, null)
    f1_current = None
    if "current" in data.columns and f1 is not None:
        f1_current = band_peak(*vibration_window(data, "current", identified, f1, rtol), f1)
    sigma = {c: float(1.0 / w) for c, w in zip(data.columns, problem.weights)}
    return Identification(
        scene=identified, fields=tuple(fields), start=problem.values(z0), value=values, std=std, correlation=corr,
        sigma=sigma, rms_residual={c: float(r) for c, r in zip(data.columns, _rms(problem, z))},
        identifiable=identifiable, status=status, iterations=iterations, simulations=problem.simulations,
        f1_hz=f1, f1_std_hz=f1_std, f1_from_current_hz=f1_current, fit_modes=fit_scene.model.modes,
        trajectory=traj, wall_time_s=time.perf_counter() - start_time, message="; ".join(notes))


@dataclass(frozen=True)
class _Pass:
    x: np.ndarray
    iterations: int
    converged: bool


def _gauss_newton(problem: FitProblem, z0: np.ndarray, max_iterations: int) -> _Pass:
    """Levenberg-Marquardt-damped Gauss-Newton within the bounds, on forward-difference Jacobians.

    Converged when the Gauss-Newton step moves every field by less than STEP_TOL of its current standard
    deviation or by less than XTOL, or the cost stops decreasing (relative COST_TOL). (Geodesic acceleration,
    Transtrum & Sethna 2012, was tried: one more simulation per iteration, its correction was rejected at every
    step on em-Ke0.2.)"""
    lo = np.array([f.z(f.lo) for f in problem.fields])
    hi = np.array([f.z(f.hi) for f in problem.fields])
    z, r = z0.copy(), problem.residual(z0)
    cost, mu = float(r @ r), 1e-3
    for it in range(1, max_iterations + 1):
        J = problem.jacobian(z)
        H, g = J.T @ J, J.T @ r
        D = np.diag(np.maximum(np.diag(H), 1e-300))
        std = np.sqrt(np.abs(np.diag(np.linalg.pinv(H))))
        gn = np.clip(z + np.linalg.lstsq(J, -r, rcond=None)[0], lo, hi) - z
        if np.all((np.abs(gn) <= STEP_TOL * std) | (np.abs(gn) <= XTOL)):
            return _Pass(z, it, True)
        for _ in range(MAX_REJECTIONS):
            step = np.clip(z + np.linalg.solve(H + mu * D, -g), lo, hi) - z
            r_new = problem.residual(z + step)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                break
            mu *= 4.0
        else:                   # no damped step decreases the cost above the XTOL floor
            return _Pass(z, it, False)
        z, r, decrease, cost = z + step, r_new, (cost - cost_new) / cost, cost_new
        mu = max(mu / 3.0, 1e-9)
        if decrease < COST_TOL:
            return _Pass(z, it, True)
    return _Pass(z, max_iterations, False)


def _fidelity_step(problem: FitProblem, scene: Scene, z: np.ndarray, J: np.ndarray) -> np.ndarray:
    """The Gauss-Newton step (nf,) from the optimum z of the fitted model to the optimum of ``scene``'s own model
    (the one identified.toml describes; it has more modes than the fitted one, or the step is 0). J is nearly
    the same for both, so one simulation of the scene's model at z gives it. It is the fitted model's
    truncation error in the values: ``identify`` adds it to them and counts it into their std."""
    if scene.model.modes <= problem.scene.model.modes or scene.model.rigid:
        return np.zeros_like(z)
    fine = FitProblem(scene, problem.data, problem.fields, problem.rtol)
    fine.weights = problem.weights
    r_fine = fine.residual(z)
    problem.simulations += fine.simulations
    return np.linalg.lstsq(J, -r_fine, rcond=None)[0]


def _rms(problem: FitProblem, z) -> np.ndarray:
    """Residual RMS per column [column units], with the n_fields degrees of freedom taken out."""
    r = problem.predicted(z) - problem.data.values
    n, m = r.shape
    dof = max(n * m - len(problem.fields), 1) / (n * m)
    return np.sqrt(np.mean(r**2, axis=0) / dof)
