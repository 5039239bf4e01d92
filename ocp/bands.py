"""Verification over a band of scene parameters: the residual of one signal at many points of the band (a robust
slew is checked between its design samples, not only at them), and the insensitivity curves of several designs
against one uncertain field (the figure the input-shaping literature reads first)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.batch import BATCH_SIZE, simulate_batch
from model.compiled import compiler
from model.dynamics import Model, build_model
from model.errors import SimulationFailed
from model.scene import Scene
from model.simulate import AUTO_COMPILE_INSTRUCTIONS, DriveSignal, Trajectory, simulate
from ocp.parallel import fork_map
from ocp.verify import high_fidelity, residual_metrics


@dataclass(frozen=True)
class BandCheck:
    """Residual vibration of one signal over a parameter band, checked densely (not only at design samples).

    fields: the dotted scene fields varied; values (n, len(fields)) the checked values (SI units; an axis sweep
    varies one field with the others nominal, random points vary all); residual (n,) the re-simulated
    residual amplitude [m] at each;
    which: "same" or "high_fidelity" (the scenes simulated); worst [m] and worst_values: the largest residual and
    where it is.
    """

    fields: tuple[str, ...]
    values: np.ndarray
    residual: np.ndarray
    which: str

    @property
    def worst(self) -> float:
        return float(np.max(self.residual))

    @property
    def worst_values(self) -> dict:
        return dict(zip(self.fields, (float(v) for v in self.values[int(np.argmax(self.residual))])))

    def to_dict(self) -> dict:
        return {"fields": list(self.fields), "which": self.which, "values": self.values.tolist(),
                "residual_amplitude": self.residual.tolist(), "worst": self.worst, "worst_at": self.worst_values,
                "points": int(self.residual.size)}


def band_points(scene: Scene, band: dict, points: int = 41, random_points: int = 0,
                seed: int = 0) -> np.ndarray:
    """Values (n, len(band)) of a dense check of ``band`` ({field: (lo, hi)} absolute): ``points`` evenly
    spaced values of each field from lo to hi (the other fields nominal), then ``random_points`` points drawn
    uniformly in the whole band (all fields varied, generator ``seed``)."""
    names = list(band)
    nominal = np.array([float(scene.value(n)) for n in names])
    rows = []
    for k, n in enumerate(names):
        for v in np.linspace(*band[n], points):
            row = nominal.copy()
            row[k] = v
            rows.append(row)
    if random_points:
        lo, hi = (np.array([band[n][i] for n in names]) for i in (0, 1))
        rows += list(lo + np.random.default_rng(seed).uniform(size=(random_points, len(names))) * (hi - lo))
    return np.array(rows).reshape(-1, len(names))


COMPILE_MIN_RUNS = 8
"""A job that simulates one model structure at least this often compiles its right-hand side with its Jacobian
(``model.compiled``, cached on disk; the default scene's 3-mode ode compiles in ~4 s and then runs 3.7x faster)
when it is small enough to compile so (``model.simulate.AUTO_COMPILE_INSTRUCTIONS``; a larger one is compiled
alone by ``compiled="auto"``). ``scripts/bench_main_job.py`` measures the effect on ``flexarm slew``."""


def compile_mode(model: Model, runs: int) -> bool | str:
    """``simulate``'s ``compiled`` for a job of ``runs`` simulations of ``model``'s structure: True from
    COMPILE_MIN_RUNS on (a C compiler and a right-hand side of at most AUTO_COMPILE_INSTRUCTIONS), else "auto"."""
    if runs >= COMPILE_MIN_RUNS and compiler() is not None and model.ode.n_instructions() <= AUTO_COMPILE_INSTRUCTIONS:
        return True
    return "auto"


def compile_band_ahead(scene: Scene, points: int) -> None:
    """Compile into the cache what ``verify_band`` loads for ``points`` runs of ``scene``'s structure (as
    ``compile_mode`` says), by a batch of two over 1 ms: a job starts the compiler early (``flexarm slew``, in a
    process of its own while it solves). Nothing to do once it is cached."""
    model = build_model(scene)
    if compile_mode(model, points) is True:
        rest = DriveSignal(np.array([0.0, 1e-3]), np.zeros((2, model.nu)), names=model.input_names)
        simulate_batch([model, model], [rest, rest], 1e-3, t_out=np.array([0.0, 1e-3]), compiled=True)


def simulate_group(models: list[Model], signal: DriveSignal, t_end: float, t_out: np.ndarray,
                   rtol: float = 1e-8, atol: float = 1e-10) -> list[Trajectory]:
    """The Trajectories of ``signal`` from rest over [0, t_end] [s] (at the times ``t_out``) on ``models``, in
    their order. The models of one structure (one shared ``ode`` Function) are integrated as stacked systems
    (``model.batch``, BATCH_SIZE at most a batch; a case's error is of the order of its own run's; a failing batch
    is simulated case by case), compiled as ``compile_mode`` says for the structure's count."""
    groups: dict = {}
    for k, m in enumerate(models):
        groups.setdefault(m.ode, []).append(k)
    out: list = [None] * len(models)
    for members in groups.values():
        for k, traj in zip(members, _simulate_structure([models[k] for k in members], signal, t_end, t_out, rtol,
                                                        atol)):
            out[k] = traj
    return out


def _simulate_structure(models: list[Model], signal: DriveSignal, t_end: float, t_out: np.ndarray,
                        rtol: float, atol: float) -> list[Trajectory]:
    """``simulate_group`` for models of one structure."""
    compiled = compile_mode(models[0], len(models))
    out = []
    for start in range(0, len(models), BATCH_SIZE):
        chunk = models[start:start + BATCH_SIZE]
        try:
            if len(chunk) < 2 or signal.hold != "linear":
                raise SimulationFailed("simulated alone")
            out += simulate_batch(chunk, [signal] * len(chunk), t_end, t_out=t_out, rtol=rtol, atol=atol,
                                  compiled=compiled is True)
        except SimulationFailed:
            out += [simulate(m, signal, t_end, t_out=t_out, rtol=rtol, atol=atol, compiled=compiled) for m in chunk]
    return out


def verify_band(scene: Scene, signal: DriveSignal, T: float, theta_T: float, band: dict, points: int = 41,
                random_points: int = 0, high_fidelity_check: bool = False, seed: int = 0,
                rtol: float = 1e-8, atol: float = 1e-10) -> BandCheck:
    """The residual amplitude [m] of ``signal`` at every point of ``band_points(scene, band, ...)``
    (``check_points``)."""
    return check_points(scene, signal, T, theta_T, band, band_points(scene, band, points, random_points, seed),
                        high_fidelity_check, rtol, atol)


def check_points(scene: Scene, signal: DriveSignal, T: float, theta_T: float, band: dict, values: np.ndarray,
                 high_fidelity_check: bool = False, rtol: float = 1e-8, atol: float = 1e-10) -> BandCheck:
    """The residual amplitude [m] of ``signal`` at the points ``values`` (n, len(band)) of ``band``, each point's
    scene (or its ``high_fidelity`` version) simulated over [0, 2T] as ``verify`` does, on its own modes. Points
    that share a model structure (a band of EI, hub inertia or motor constants: parameters of one built model) are
    simulated together (``simulate_group``)."""
    scenes = []
    for row in values:
        s = scene
        for name, v in zip(band, row):
            s = s.replace(name, float(v))
        scenes.append(high_fidelity(s) if high_fidelity_check else s)
    t_end = 2.0 * T
    t_out = np.linspace(0.0, t_end, int(round(t_end * 1000)) + 1)
    trajs = simulate_group([build_model(s) for s in scenes], signal, t_end, t_out, rtol, atol)
    residual = np.array([residual_metrics(traj, T, theta_T, s, t_end).residual_amplitude
                         for traj, s in zip(trajs, scenes)])
    return BandCheck(tuple(band), values, residual, "high_fidelity" if high_fidelity_check else "same")


INSENSITIVITY_BAND = (0.64, 1.44)
"""EI factors of the default insensitivity curve: the first frequency +-20 % (f ~ sqrt(EI))."""
INSENSITIVITY_LEVEL = 0.05
"""The input-shaping literature's tolerance: a design is insensitive where it leaves at most 5 % of the yardstick."""


@dataclass(frozen=True)
class Insensitivity:
    """Residual vibration against one uncertain field for several designs (the curve input shaping is judged by).

    field: the dotted scene field; values (n,) its checked values (SI) and factors (n,) over the nominal;
    residual: {design: (n,) residual amplitude [m]}; yardstick [m]: the rigid cycloid's residual on the nominal
    scene; level [m]: INSENSITIVITY_LEVEL x yardstick; band: (lo, hi) of the field; widths: {design: the
    frequency-equivalent width (sqrt of the factor range, for EI) of the widest interval around the nominal where
    the residual stays below the level, or 0}.
    """

    field: str
    values: np.ndarray
    factors: np.ndarray
    residual: dict
    yardstick: float
    level: float
    band: tuple

    def width(self, design: str) -> float:
        """Width of the band of factors around the nominal (the longest run of checked points containing the
        point closest to factor 1) where ``design`` leaves at most ``level`` [m]; in frequency terms for EI
        (f ~ sqrt(EI): sqrt(hi) - sqrt(lo)), in factors otherwise; 0 if the nominal itself is above."""
        ok = self.residual[design] <= self.level
        k = int(np.argmin(np.abs(self.factors - 1.0)))
        if not ok[k]:
            return 0.0
        lo = hi = k
        while lo > 0 and ok[lo - 1]:
            lo -= 1
        while hi < ok.size - 1 and ok[hi + 1]:
            hi += 1
        f_lo, f_hi = self.factors[lo], self.factors[hi]
        return float(np.sqrt(f_hi) - np.sqrt(f_lo)) if self.field == "arm.EI" else float(f_hi - f_lo)

    def to_dict(self) -> dict:
        return {"field": self.field, "values": self.values.tolist(), "factors": self.factors.tolist(),
                "residual_amplitude": {k: v.tolist() for k, v in self.residual.items()},
                "yardstick": self.yardstick, "level": self.level, "level_fraction": INSENSITIVITY_LEVEL,
                "band": list(self.band), "width": {k: self.width(k) for k in self.residual}}


def insensitivity(scene: Scene, signals: dict, T: float, theta_T: float, yardstick: float,
                  band: tuple[str, float, float] | None = None, points: int = 41) -> Insensitivity:
    """The residual of each signal of ``signals`` ({design: DriveSignal}) over ``band`` = (field, lo, hi)
    absolute (default: arm.EI over INSENSITIVITY_BAND of the nominal) at ``points`` evenly spaced values and the
    nominal (``curve_values``), on ``scene``; ``yardstick`` [m] scales the INSENSITIVITY_LEVEL line."""
    residual = fork_map(lambda sig: insensitivity_residual(scene, sig, T, theta_T, band, points), signals.values())
    return insensitivity_curve(scene, dict(zip(signals, residual)), yardstick, band, points)


def curve_values(scene: Scene, field: str, lo: float, hi: float, points: int) -> np.ndarray:
    """The values (n,) of ``field`` on an insensitivity curve: ``points`` evenly spaced from lo to hi, and the
    scene's nominal value where it lies inside the band but not on that grid (so n = points + 1): the curve and
    ``Insensitivity.width`` then see every design at the nominal, where an optimal design is quietest (EI over
    0.64..1.44 at 11 points steps by 0.08 and passes 1.0 by)."""
    values = np.linspace(lo, hi, points)
    nominal = float(scene.value(field))
    if lo < nominal < hi and not np.any(np.isclose(values, nominal, rtol=1e-12, atol=0.0)):
        values = np.sort(np.r_[values, nominal])
    return values


def insensitivity_residual(scene: Scene, signal: DriveSignal, T: float, theta_T: float,
                           band: tuple[str, float, float] | None = None, points: int = 41,
                           nominal_residual: float | None = None) -> np.ndarray:
    """One signal's residual amplitude [m] (n,) at the ``curve_values`` of ``insensitivity``'s curve
    (``check_points``). ``nominal_residual`` [m]: the signal's residual on ``scene`` itself as ``verify`` measured
    it, taken as the curve's nominal point instead of a simulation of its own (so that the curve and the design's
    verification give one number there: a point checked in a batch differs from a run alone by the integration
    error, up to ~20 % for a residual 1e-5 of the slew's peak deflection, BENCHMARKS.md)."""
    field, lo, hi = _band(scene, band)
    values = curve_values(scene, field, lo, hi, points)
    at_nominal = values == float(scene.value(field))
    if nominal_residual is None or not at_nominal.any():
        return check_points(scene, signal, T, theta_T, {field: (lo, hi)}, values[:, None]).residual
    residual = np.full(values.size, float(nominal_residual))
    residual[~at_nominal] = check_points(scene, signal, T, theta_T, {field: (lo, hi)},
                                         values[~at_nominal][:, None]).residual
    return residual


def insensitivity_curve(scene: Scene, residual: dict, yardstick: float,
                        band: tuple[str, float, float] | None = None, points: int = 41,
                        verified: dict | None = None) -> Insensitivity:
    """``insensitivity``'s curves from the residuals {design: (n,) [m]} of ``insensitivity_residual``;
    ``verified`` {design: residual [m] on ``scene`` as ``verify`` measured it} sets those designs' nominal points
    (``insensitivity_residual``'s ``nominal_residual``, for a design verified after its curve was checked)."""
    field, lo, hi = _band(scene, band)
    nominal = float(scene.value(field))
    values = curve_values(scene, field, lo, hi, points)
    factors = values / nominal if nominal else values
    verified = verified or {}
    residual = {name: np.where(values == nominal, verified[name], r) if name in verified else r
                for name, r in residual.items()}
    return Insensitivity(field, values, factors, residual, yardstick, INSENSITIVITY_LEVEL * yardstick, (lo, hi))


def _band(scene: Scene, band: tuple[str, float, float] | None) -> tuple[str, float, float]:
    """``band``, or the default: arm.EI over INSENSITIVITY_BAND of the nominal."""
    return band or ("arm.EI", INSENSITIVITY_BAND[0] * scene.arm.EI, INSENSITIVITY_BAND[1] * scene.arm.EI)
