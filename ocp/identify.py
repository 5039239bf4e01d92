"""Identification of a scene's physics parameters from measured signals: weighted least squares over the trajectory.

``identify(scene, data, fields)`` fits dotted scene fields (``FITTABLE``) so that the scene's own model, simulated
under the measured drive, reproduces the measured columns (``MEASURED_COLUMNS``, any subset).

Method (single shooting, Gauss-Newton). Every residual is a CVODES simulation (``model.simulate.simulate``, the
same model as simulation and design; rtol 1e-8) of the fitted model from rest under the measured drive (linear
between its samples), sampled at the measurement times. A Levenberg-Marquardt-damped Gauss-Newton within the
bounds (``_gauss_newton``) minimises sum_c sum_k ((y_c,k(z) - m_c,k) / sigma_c)^2 over z = log(value / scale)
(or value / scale for fields that may be 0). Its Jacobian is by forward differences of whole simulations: the
fields held in the model's parameter vector p (EI, motor constants, hub inertia, damping) reuse one built
Function (no rebuild), while root.K_e and the payload change the mode shapes and rebuild the model (0.05-0.1 s
for 2 modes, a cached structure each). Chosen over CasADi's integrator sensitivities, which cost 7-10x one
simulation per direction here (6 s at 1 kHz, 2 modes, measured), over a fixed-step RK4 (1 ms, smooth in the
parameters, but 1.3-2.5x slower than CVODES per run), and over multiple shooting or collocation, whose
6000-interval NLP alone is larger than the 30 s budget. Cost: (1 + n_fields) simulations per iteration, plus
2 n_fields for the final central-difference Jacobian (COV_STEP) and one of the scene's own model.

Single shooting is non-convex in the frequencies: a start more than ~1/(4 f T_data) off in a mode's frequency
(1 % for 9 Hz over 6 s) can lock onto a wrong phase, and Gauss-Newton crawls along the curved valley of EI
against K_e at constant f1. The start is therefore taken from the spectrum (``_spectral_start``): K_e from the
ratio f2/f1 of the first two peaks, then EI from f1 ~ sqrt(EI) (exact for the arm at fixed K_e = K_t l / EI),
each measured in the data and in the initial model's simulation by the same estimator. On em-Ke0.2 with EI
10 % and K_e 25 % off this lands within 1 % and the fit takes 6 iterations instead of 10-23.

Statistics. The noise sigma_c per column is first estimated from the data alone (second differences: white noise
of std s gives std sqrt(6) s, a smooth 1 kHz signal almost none), then replaced by the residual RMS at the
optimum and the fit continued with those weights. The covariance of the values has two parts:
- statistical: (J^T W J)^-1, W = diag(1/sigma_c^2), from the central-difference Jacobian at the optimum, or the
  Newey-West sandwich over two first-mode periods where that is larger (a model that is not the data's leaves
  smooth, correlated residuals, for which (J^T W J)^-1 claims far too much: ``_covariance``);
- truncation: the fitted model has fewer modes (DEFAULT_FIT_MODES) than the scene it writes; one Gauss-Newton
  step of the scene's own model from the optimum (one simulation, same J) gives the shift delta of the
  optimum. The values reported are the optimum + delta (the scene's model's values) and delta delta^T is added
  to the covariance (a known direction, conservatively the whole shift). On em-Ke0.2 data from the 6-mode exact
  model the 2-mode fit is 0.16 % off in EI, the corrected value 0.02 %, the statistical std alone 0.04 %.
ci95 = value -+ 1.96 std (linearised). A field is *not identifiable* when the data hardly constrain it
(std > MAX_RELATIVE_STD of its value) or when J^T W J is singular in its direction (it has no effect, or
only a combination with another field has); ``status`` says which, naming a correlated partner.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.analysis import coupled_frequencies, first_frequency_hz
from model.dynamics import build_model
from model.errors import InputError, SceneError
from model.scene import Scene
from model.simulate import DRIVE_COLUMNS, DriveSignal, Trajectory, simulate
from ocp.spectra import peak_frequency, spectrum

FITTABLE = ("arm.EI", "root.K_e", "hub.extra_inertia", "payload.mass", "payload.inertia", "motor.R_a",
            "motor.K_m", "motor.K_b", "motor.B", "model.damping")
"""Dotted scene fields ``identify`` can fit (the physics parameters)."""
MEASURED_COLUMNS = ("theta", "theta_dot", "current", "tip_deflection")
"""Columns a data file may carry (SI units: rad, rad/s, A, m), at least one."""
DEFAULT_FIT_MODES = 2
"""Assumed modes of the fitted model (at most the scene's): the data's higher modes carry little energy, and each
mode more costs ~2x per simulation (em-Ke0.2, 6 s: 0.5 s with 2 modes, 2.0 s with 3)."""
BOUND_FACTOR = 10.0         # default bounds of a nonzero field: initial / 10 .. initial * 10
FD_STEP = 1e-4              # forward-difference step in z of the Gauss-Newton Jacobian (relative, for log fields)
COV_STEP = 1e-3             # central-difference step of the covariance Jacobian: FD noise of CVODES at rtol 1e-8 is
                            # ~1e-7/1e-3 (measured 0.5 % on EI and 0.15 % on K_e against rtol 1e-12)
MAX_RELATIVE_STD = 0.25     # std above a quarter of the value (or of the scale of a zero value): not identifiable
MAX_CORRELATION = 0.999     # |correlation| above this, a poorly determined field is named with its partner
STEP_TOL = 0.2             # Gauss-Newton stops when a step is below this fraction of every field's std
COST_TOL = 1e-10            # ... or the cost decreases by less than this fraction
XTOL = 1e-6                 # ... or the step is below this (relative): the integration's accuracy (rtol 1e-8)
                            # floors the cost there, and noiseless data would iterate on that floor
MAX_REJECTIONS = 6          # rejected (damped more) trial steps before the pass gives up
HAC_PERIODS = 2.0           # Newey-West lag of the covariance: two first-mode periods (the residuals' correlation)
SINGULAR = 1e-7             # eigenvalues of the correlation form of J^T W J below SINGULAR x the largest are null
                            # directions: the central-difference Jacobian is accurate to ~1e-3 (COV_STEP), so an
                            # exactly dependent pair of columns shows an eigenvalue ratio of up to ~(1e-3)^2
SPECTRAL_BAND = (0.5, 1.5)  # the first-mode peak is searched in this band around the initial model's f1
SECOND_MODE_BAND = (0.75, 1.35)  # ... the second mode's around its f2 (below the third mode's in every preset)
RINGDOWN_PERIODS = 10       # a free ring-down of at least this many first-mode periods is the spectral window
Z95 = 1.959963984540054     # two-sided 95 % quantile of the normal distribution


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured data: sample times t [s] (n,), strictly increasing; the drive (``DriveSignal`` on t, linear
    hold); the measured ``columns`` (names from MEASURED_COLUMNS) and their ``values`` (n, len(columns)), SI."""

    t: np.ndarray
    drive: DriveSignal
    columns: tuple[str, ...]
    values: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.columns.index(name)]

    @classmethod
    def from_csv(cls, path: str | Path, drive_kind: str) -> "Measurements":
        """Read a CSV with a header row: ``t``, the drive's column (voltage or torque) and measured columns
        (other columns are ignored). Raises InputError naming the column for every defect."""
        if drive_kind == "angle":
            raise SceneError("drive.kind", drive_kind, "identification needs a voltage or torque drive")
        try:
            with open(path, newline="") as fh:
                rows = [r for r in csv.reader(fh) if r]
        except OSError as exc:
            raise InputError(f"data = {path}: {exc.strerror}") from None
        if len(rows) < 2:
            raise InputError(f"data = {path}: needs a header row and data rows")
        header = [h.strip() for h in rows[0]]
        drive = DRIVE_COLUMNS[drive_kind]
        for name in ("t",) + drive:
            if name not in header:
                raise InputError(f"{name} = (missing): a {drive_kind}-driven scene needs column {name!r} "
                                 f"(the file has {', '.join(header)})")
        measured = tuple(c for c in MEASURED_COLUMNS if c in header)
        if not measured:
            raise InputError(f"columns = {','.join(header)}: no measured column (give at least one of "
                             f"{', '.join(MEASURED_COLUMNS)})")
        names = ("t",) + drive + measured
        data = np.empty((len(rows) - 1, len(names)))
        for j, name in enumerate(names):
            col = header.index(name)
            for k, row in enumerate(rows[1:]):
                text = row[col].strip() if col < len(row) else ""
                try:
                    data[k, j] = float(text)
                except ValueError:
                    raise InputError(f"{name} = {text or '(empty)'}: not a number (data row {k + 1})") from None
                if not math.isfinite(data[k, j]):
                    raise InputError(f"{name} = {text}: not a finite number (data row {k + 1})")
        return cls.of(data[:, 0], data[:, 1:1 + len(drive)], measured, data[:, 1 + len(drive):], drive)

    def to_csv(self, path: str | Path) -> None:
        """Write t, the drive and the measured columns with a header row (the file ``from_csv`` reads)."""
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(("t",) + self.drive.names + self.columns)
            w.writerows([[f"{v:.12g}" for v in row] for row in np.column_stack([self.t, self.drive.values,
                                                                                  self.values])])

    @classmethod
    def of(cls, t, drive_values, columns, values, drive_names=("voltage",)) -> "Measurements":
        """Measurements from arrays (t (n,), drive_values (n, nu), values (n, m)), checked as from_csv checks."""
        t = np.asarray(t, dtype=float)
        if t.size < 10:
            raise InputError(f"t = ({t.size} samples): need at least 10 samples")
        steps = np.diff(t)
        if not np.all(steps > 0):
            k = int(np.flatnonzero(~(steps > 0))[0]) + 1
            raise InputError(f"t = {t[k]:g}: times must increase strictly (data row {k + 1}, after {t[k - 1]:g})")
        if t[0] != 0.0:
            raise InputError(f"t = {t[0]:g}: the data must start at t = 0 (the arm at rest there)")
        unknown = [c for c in columns if c not in MEASURED_COLUMNS]
        if unknown:
            raise InputError(f"column = {unknown[0]}: not a measurable signal ({', '.join(MEASURED_COLUMNS)})")
        values = np.asarray(values, dtype=float).reshape(t.size, len(columns))
        for name, col in zip(tuple(drive_names) + tuple(columns),
                             np.column_stack([np.asarray(drive_values, float).reshape(t.size, -1), values]).T):
            bad = np.flatnonzero(~np.isfinite(col))
            if bad.size:
                raise InputError(f"{name} = {col[bad[0]]}: not a finite number (data row {bad[0] + 1})")
        return cls(t, DriveSignal(t, drive_values, names=tuple(drive_names)), tuple(columns), values)


@dataclass(frozen=True)
class FitField:
    """One fitted field: dotted name, initial value (the scene's), bounds lo..hi and a scale.

    The unknown of the least squares is z = log(value / scale) where the bounds are positive (EI, K_e, motor
    constants: the valleys of a frequency, f ~ sqrt(EI) g(K_e), are straighter in logarithms), else
    z = value / scale (fields that may be 0).
    """

    name: str
    initial: float
    lo: float
    hi: float
    scale: float

    @property
    def log(self) -> bool:
        return self.lo > 0

    def z(self, value):
        return np.log(value / self.scale) if self.log else value / self.scale

    def value(self, z):
        return self.scale * np.exp(z) if self.log else self.scale * z

    def dvalue_dz(self, z):
        return self.value(z) if self.log else self.scale


def parse_fields(text: str, scene: Scene) -> tuple[FitField, ...]:
    """``"arm.EI,root.K_e=0.05:0.5"`` -> FitFields; "EI" is short for arm.EI. Raises SceneError naming the field
    (unknown, not fittable, clamped root, bounds that exclude the scene's value) or InputError (syntax)."""
    out = []
    for part in [p.strip() for p in text.split(",") if p.strip()]:
        name, sep, bounds = part.partition("=")
        name = {"EI": "arm.EI"}.get(name.strip(), name.strip())
        lo = hi = None
        if sep:
            a, colon, b = bounds.partition(":")
            try:
                lo, hi = float(a), float(b)
            except ValueError:
                raise InputError(f"{name} = {bounds}: bounds must be LO:HI numbers") from None
            if not colon or not lo < hi:
                raise InputError(f"{name} = {bounds}: bounds must be LO:HI with LO < HI")
        out.append(fit_field(scene, name, lo, hi))
    if not out:
        raise InputError(f"--fit = {text!r}: name at least one field ({', '.join(FITTABLE)})")
    names = [f.name for f in out]
    if len(set(names)) < len(names):
        raise InputError(f"--fit = {text}: a field is named twice")
    return tuple(out)


def fit_field(scene: Scene, name: str, lo: float | None = None, hi: float | None = None) -> FitField:
    """The FitField of a dotted field of ``scene`` with bounds (default: see ``_default_bounds``)."""
    table, _, key = name.partition(".")
    value = getattr(getattr(scene, table, None), key, None) if key else None
    if value is None or isinstance(value, (bool, str)):
        scene.replace(name, value)          # raises "unknown scene field" for a name that is not a field
    if name not in FITTABLE:
        raise SceneError(name, value, f"cannot be fitted (fittable: {', '.join(FITTABLE)})")
    if not math.isfinite(value):
        raise SceneError(name, value, "a clamped root cannot be fitted: give a finite initial K_e in the scene")
    if scene.drive.kind == "torque" and name.startswith("motor.") and name != "motor.B":
        raise SceneError(name, value, "a torque-driven model has no motor circuit: this field has no effect")
    scale = abs(value) if value != 0 else _zero_scale(scene, name)
    d_lo, d_hi = _default_bounds(value, scale)
    lo, hi = (d_lo if lo is None else lo), (d_hi if hi is None else hi)
    if not lo <= value <= hi:
        raise SceneError(name, value, f"the scene's value is outside the bounds {lo:g}:{hi:g}")
    return FitField(name, float(value), float(lo), float(hi), float(scale))


def _zero_scale(scene: Scene, name: str) -> float:
    """A natural size of a field whose initial value is 0 (its FD step and 'relative' std refer to it)."""
    m_A, l = scene.arm.mass, scene.arm.length
    mot = scene.motor
    return {"payload.mass": m_A, "payload.inertia": m_A * l**2, "hub.extra_inertia": scene.inertia_total,
            "motor.B": max(mot.torque_constant * mot.emf_constant / mot.R_a, 1e-6), "model.damping": 0.01}[name]


def _default_bounds(value: float, scale: float) -> tuple[float, float]:
    if value > 0:
        return value / BOUND_FACTOR, value * BOUND_FACTOR
    return 0.0, BOUND_FACTOR * scale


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


class _Problem:
    """Residuals and Jacobians of one fit: scaled unknowns z -> weighted residuals (n m,), simulations counted."""

    def __init__(self, scene: Scene, data: Measurements, fields, rtol: float):
        self.scene, self.data, self.fields, self.rtol = scene, data, fields, rtol
        self.weights = np.ones(len(data.columns))
        self.simulations = 0
        self._cache: dict = {}

    def scene_at(self, z) -> Scene:
        s = self.scene
        for f, v in zip(self.fields, self.values(z)):
            s = s.replace(f.name, float(v))
        return s

    def values(self, z) -> np.ndarray:
        return np.array([f.value(zk) for f, zk in zip(self.fields, z)])

    def simulate(self, z) -> Trajectory:
        key = tuple(np.asarray(z, float))
        if key not in self._cache:
            d = self.data
            traj = simulate(self.scene_at(z), d.drive, float(d.t[-1]), t_out=d.t, rtol=self.rtol,
                            atol=self.rtol * 1e-2)
            if not traj.success or traj.t.size != d.t.size:
                raise _SimulationFailed(traj.message)
            self.simulations += 1
            self._cache = {key: traj}       # least_squares asks for the last point's Jacobian next
        return self._cache[key]

    def predicted(self, z) -> np.ndarray:
        traj = self.simulate(z)
        return np.column_stack([traj[c] for c in self.data.columns])

    def residual(self, z) -> np.ndarray:
        try:
            return ((self.predicted(z) - self.data.values) * self.weights).ravel()
        except _SimulationFailed:
            return np.full(self.data.values.size, 1e10)     # a trial step the integrator cannot follow: rejected

    def jacobian(self, z, step: float = FD_STEP, central: bool = False) -> np.ndarray:
        """d residual / dz (n m, nf) by forward (central) differences of step in z."""
        z = np.asarray(z, float)
        base = None if central else self.residual(z)
        cols = []
        for k, f in enumerate(self.fields):
            lo, hi = f.z(f.lo), f.z(f.hi)
            up = z[k] + step <= hi
            zp, zm = z.copy(), z.copy()
            if central and z[k] - step >= lo and up:
                zp[k] += step
                zm[k] -= step
                cols.append((self.residual(zp) - self.residual(zm)) / (2 * step))
            else:
                zp[k] = z[k] + step if up else z[k] - step
                r0 = self.residual(z) if base is None else base
                cols.append((self.residual(zp) - r0) / (zp[k] - z[k]))
        return np.column_stack(cols)


class _SimulationFailed(Exception):
    pass


def simulated_measurements(scene: Scene, signal: DriveSignal, t: np.ndarray, noise: dict,
                           seed: int = 0, rtol: float = 1e-10) -> Measurements:
    """Data as a rig would record it: ``signal`` sampled at t [s] (n,) drives ``scene`` (linear between the samples,
    exactly what the data file will say), and each column of ``noise`` ({column: std}, SI) gets white Gaussian
    noise of that std. For tests, benchmarks and trying the command."""
    t = np.asarray(t, dtype=float)
    drive = DriveSignal(t, signal(t), names=signal.names)
    traj = simulate(scene, drive, float(t[-1]), t_out=t, rtol=rtol, atol=rtol * 1e-2, raise_on_failure=True)
    rng = np.random.default_rng(seed)
    columns = tuple(noise)
    values = np.column_stack([traj[c] + s * rng.standard_normal(t.size) for c, s in noise.items()])
    return Measurements.of(t, drive.values, columns, values, signal.names)


def noise_estimate(y: np.ndarray) -> float:
    """Std of white noise in a densely sampled smooth signal y (n,), from its second differences (robust MAD):
    the second difference of white noise of std s has std sqrt(6) s; the smooth signal contributes ~y'' dt^2."""
    d2 = np.diff(y, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


def band_peak(t: np.ndarray, y: np.ndarray, f_guess: float, band=SPECTRAL_BAND) -> float | None:
    """The largest spectral peak [Hz] of y(t) in band x f_guess (Hann window, linear trend removed)."""
    f, amp = spectrum(t, y)
    inside = f <= band[1] * f_guess
    return peak_frequency(f[inside], amp[inside], f_min=band[0] * f_guess)


def vibration_window(data: Measurements, column: str, scene: Scene, f_guess: float,
                     rtol: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """The part of a measured column where the arm's vibration dominates: the free ring-down after the drive's
    last change (|u - u_end| > 1e-3 of its peak) when it lasts RINGDOWN_PERIODS periods of f_guess [Hz]; else
    the whole record minus the RIGID model's simulation of the drive (the slew, whose spectrum would leak over
    the first mode). Returns (t [s], y) of the window."""
    u = data.drive.values
    moving = np.flatnonzero(np.any(np.abs(u - u[-1]) > 1e-3 * np.max(np.abs(u)), axis=1))
    t_quiet = data.t[moving[-1] + 1] if moving.size and moving[-1] + 1 < data.t.size else data.t[-1]
    if (data.t[-1] - t_quiet) * f_guess >= RINGDOWN_PERIODS:
        window = data.t >= t_quiet
        return data.t[window], data[column][window]
    rigid = simulate(scene.with_model(rigid=True), data.drive, float(data.t[-1]), t_out=data.t, rtol=rtol)
    slew = rigid[column] if column in rigid.state_names + rigid.output_names else 0.0
    return data.t, data[column] - slew


def _spectral_start(problem: _Problem, z0: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """z0 with EI (and root.K_e, when both are fitted) moved to match the data's spectral peaks.

    The first two modes' peaks are read from the data and from the initial model's simulation in the same
    column and window (``vibration_window``), so that the estimator's biases cancel in their ratios. K_e
    first: the frequency ratio f2/f1 depends on K_e alone (at a fixed payload), so the free-hub ratio of the
    model is solved (secant in log K_e) for the initial model's ratio times the data's over the initial
    simulation's. Then EI by f1 ~ sqrt(EI) (exact for the arm at fixed K_e = K_t l / EI)."""
    names = [f.name for f in problem.fields]
    data, z = problem.data, z0.copy()
    column = next((c for c in ("tip_deflection", "current", "theta_dot", "theta") if c in data.columns))
    scene0 = problem.scene_at(z0)
    f1_0 = first_frequency_hz(scene0)
    sim = Measurements(data.t, data.drive, (column,), problem.predicted(z0)[:, [data.columns.index(column)]])
    peaks = {}
    for label, src in (("data", data), ("model", sim)):
        t, y = vibration_window(src, column, scene0, f1_0, problem.rtol)
        peaks[label] = (band_peak(t, y, f1_0), None)
        if "root.K_e" in names and scene0.model.modes >= 2:
            peaks[label] = (peaks[label][0], band_peak(t, y, first_frequency_hz(scene0, 1), SECOND_MODE_BAND))
    (f1_d, f2_d), (f1_m, f2_m) = peaks["data"], peaks["model"]
    if not (f1_d and f1_m):
        return z0, [f"spectral start: no first-mode peak in {column} near {f1_0:.4g} Hz, kept the scene's values"]
    notes = []
    if f2_d and f2_m:
        k = names.index("root.K_e")
        fk = problem.fields[k]
        target = _mode_ratio(scene0) * (f2_d / f1_d) / (f2_m / f1_m)
        K_e = _solve_ratio(scene0, target, fk.lo, fk.hi)
        z[k] = fk.z(K_e)
        scale_f1 = first_frequency_hz(scene0) / first_frequency_hz(scene0.replace("root.K_e", K_e))
        notes.append(f"K_e start from f2/f1 = {f2_d / f1_d:.5g} in the {column} data ({f2_m / f1_m:.5g} in the "
                     f"initial model): K_e = {K_e:.5g}")
    else:
        scale_f1 = 1.0
    if "arm.EI" in names:
        k = names.index("arm.EI")
        fk = problem.fields[k]
        factor = (f1_d / f1_m * scale_f1) ** 2
        z[k] = fk.z(np.clip(fk.value(z0[k]) * factor, fk.lo, fk.hi))
        notes.append(f"EI start from the {column} spectrum: f1 {f1_d:.5g} Hz in the data, {f1_m:.5g} Hz in the "
                     f"initial model -> EI x {factor:.4g}")
    return z, notes


def _mode_ratio(scene: Scene) -> float:
    w = coupled_frequencies(build_model(scene))
    return float(w[1] / w[0])


def _solve_ratio(scene: Scene, target: float, lo: float, hi: float, iterations: int = 8) -> float:
    """K_e in [lo, hi] whose free-hub f2/f1 is ``target`` (secant in log K_e from the scene's K_e)."""
    x0 = math.log(scene.root.K_e)
    g0 = _mode_ratio(scene) - target
    x1 = x0 + 0.05
    for _ in range(iterations):
        g1 = _mode_ratio(scene.replace("root.K_e", math.exp(x1))) - target
        if g1 == g0 or abs(g1) < 1e-6 * target:
            break
        x0, x1, g0 = x1, float(np.clip(x1 - g1 * (x1 - x0) / (g1 - g0), math.log(lo), math.log(hi))), g1
    return math.exp(x1)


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
    problem = _Problem(fit_scene, data, fields, rtol)
    problem.weights = 1.0 / np.array([max(noise_estimate(data[c]), 1e-9 * np.ptp(data[c]), 1e-300)
                                      for c in data.columns])
    z0 = np.array([f.z(f.initial) for f in fields])
    notes = []
    try:
        if {"arm.EI", "root.K_e"} & {f.name for f in fields} and not fit_scene.model.rigid:
            z0, notes = _spectral_start(problem, z0)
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
    except _SimulationFailed as exc:
        raise SceneError(fields[0].name, fields[0].initial, f"the fitted model could not be simulated: {exc}") \
            from None
    f1_fit = None if fit_scene.model.rigid else first_frequency_hz(problem.scene_at(z))
    lag = 0 if f1_fit is None else int(math.ceil(HAC_PERIODS / (f1_fit * float(np.median(np.diff(data.t))))))
    std_z, corr, null = _covariance(J, r, len(data.columns), lag)
    if not np.any(null):        # the truncation error is one known direction: C = C_stat + delta delta^T
        C = corr * np.outer(std_z, std_z) + np.outer(delta, delta)
        std_z = np.sqrt(np.diag(C))
        corr = C / np.outer(std_z, std_z)
        z = np.clip(z + delta, [f.z(f.lo) for f in fields], [f.z(f.hi) for f in fields])
    values = problem.values(z)
    std = std_z * np.array([f.dvalue_dz(zk) for f, zk in zip(fields, z)])
    identifiable = {}
    reasons = []
    for k, f in enumerate(fields):
        size = abs(values[k]) if values[k] != 0 else f.scale
        why = None
        if null[k] or not np.isfinite(std[k]):
            partner = [fields[j].name for j in range(len(fields)) if j != k and null[j] and abs(corr[k, j]) == 1]
            why = ((f"only a combination with {', '.join(partner)} is determined" if partner
                    else "no effect on the measured columns") + ": J^T W J is singular")
        elif std[k] > MAX_RELATIVE_STD * size:
            partner = [fields[j].name for j in range(len(fields))
                       if j != k and abs(corr[k, j]) > MAX_CORRELATION]
            why = f"relative std {std[k] / size:.3g}" + (
                f"; |correlation| > {MAX_CORRELATION} with {', '.join(partner)}: only a combination is determined"
                if partner else "")
        identifiable[f.name] = why is None
        if why:
            reasons.append(f"{f.name} ({why})")
    status = "ok" if not reasons else "not identifiable: " + "; ".join(reasons)
    if not converged:
        status = ("not converged" if status == "ok" else status + "; not converged")
    identified = scene
    for f, v in zip(fields, values):
        identified = identified.replace(f.name, float(v))
    identified = dataclasses.replace(identified, name=f"{scene.name}-identified")
    f1, f1_std = _f1_with_std(identified, fields, values, std, corr, null)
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


def _gauss_newton(problem: _Problem, z0: np.ndarray, max_iterations: int) -> _Pass:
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


def _fidelity_step(problem: _Problem, scene: Scene, z: np.ndarray, J: np.ndarray) -> np.ndarray:
    """The Gauss-Newton step (nf,) from the optimum z of the fitted model to the optimum of ``scene``'s own model
    (the one identified.toml describes; it has more modes than the fitted one, or the step is 0). J is nearly
    the same for both, so one simulation of the scene's model at z gives it. It is the fitted model's
    truncation error in the values: ``identify`` adds it to them and counts it into their std."""
    if scene.model.modes <= problem.scene.model.modes or scene.model.rigid:
        return np.zeros_like(z)
    fine = _Problem(scene, problem.data, problem.fields, problem.rtol)
    fine.weights = problem.weights
    r_fine = fine.residual(z)
    problem.simulations += fine.simulations
    return np.linalg.lstsq(J, -r_fine, rcond=None)[0]


def _rms(problem: _Problem, z) -> np.ndarray:
    """Residual RMS per column [column units], with the n_fields degrees of freedom taken out."""
    r = problem.predicted(z) - problem.data.values
    n, m = r.shape
    dof = max(n * m - len(problem.fields), 1) / (n * m)
    return np.sqrt(np.mean(r**2, axis=0) / dof)


def _covariance(J: np.ndarray, r: np.ndarray, m: int, lag: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """std (nf,), correlation (nf, nf) and a null-direction flag (nf,) of the unknowns z.

    J (N, nf): the weighted residual Jacobian; r (N,): the weighted residuals, sample-major over m columns.
    Classical: C = (J^T J)^-1 (weights 1/sigma). Residuals of a model that is not the data's (fewer modes, another
    shortening) are not white: they are smooth, correlated over a vibration period, and C then claims far too
    much. So C is also estimated by the sandwich (J^T J)^-1 S (J^T J)^-1 with S the Newey-West (Bartlett kernel,
    ``lag`` samples) long-run covariance of the per-sample scores g_k = sum_c J_kc r_kc; each field keeps the
    larger of the two variances. J^T J is inverted by eigen-decomposition: a direction whose eigenvalue is below
    SINGULAR x the largest has infinite variance (fields with a component in it are flagged)."""
    H = J.T @ J
    d = np.sqrt(np.diag(H))
    dead = d <= 1e-300                       # a field that moves no residual at all
    dn = np.where(dead, 1.0, d)
    lam, V = np.linalg.eigh(H / np.outer(dn, dn))
    null_dirs = lam <= SINGULAR * max(float(lam[-1]), 1e-300)     # a dead field's eigenvalue is 0
    inv = np.where(null_dirs, 0.0, 1.0 / np.where(null_dirs, 1.0, lam))
    Hinv = (V * inv) @ V.T / np.outer(dn, dn)
    g = (J * r[:, None]).reshape(-1, m, J.shape[1]).sum(axis=1)
    S = g.T @ g
    for lag_k in range(1, min(lag, g.shape[0] - 1) + 1):
        G = g[lag_k:].T @ g[:-lag_k]
        S += (1.0 - lag_k / (lag + 1.0)) * (G + G.T)
    C = Hinv @ S @ Hinv
    inflate = np.sqrt(np.maximum(1.0, np.diag(Hinv) / np.maximum(np.diag(C), 1e-300)))
    C = C * np.outer(inflate, inflate)
    null = np.any(np.abs(V[:, null_dirs]) > 1e-3, axis=1) | dead
    std = np.sqrt(np.clip(np.diag(C), 0.0, None))
    std[null] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = C / np.outer(std, std)
    if null_dirs.any():         # in a null direction the fields move together: the direction's cosines say how
        v = V[:, null_dirs][:, 0]
        corr = np.where(np.outer(null, null), np.sign(np.outer(v, v)), corr)
    np.fill_diagonal(corr, 1.0)
    return std, np.nan_to_num(corr, nan=0.0), null


def _f1_with_std(scene: Scene, fields, values, std, corr, null) -> tuple[float | None, float | None]:
    """First coupled frequency [Hz] of the identified scene and its std by the delta method (forward differences
    of the frequency over each field); None for a rigid scene, std None when a field is in a null direction."""
    if scene.model.rigid:
        return None, None
    f1 = first_frequency_hz(scene)
    if np.any(null):
        return f1, None
    grad = np.zeros(len(fields))
    for k, f in enumerate(fields):
        h = FD_STEP * f.scale
        v = values[k] + h if values[k] + h <= f.hi else values[k] - h
        grad[k] = (first_frequency_hz(scene.replace(f.name, float(v))) - f1) / (v - values[k])
    cov = np.outer(std, std) * corr
    return f1, float(math.sqrt(max(grad @ cov @ grad, 0.0)))
