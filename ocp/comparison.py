"""The main job's comparison: the rigid and shaped baselines and the optimal slew, each verified the same way.

``compare_slews(scene, theta_T, T, vmax, imax, result)`` verifies every baseline of ``ocp.baselines.baselines`` on the
scene and on its high-fidelity version (``ocp.verify.high_fidelity``) and takes the optimal slew's own
verification from ``result`` (an ``ocp.slew_result.SlewResult``); ``Comparison.summary()`` is the ``summary.json`` of
``flexarm slew`` (one entry per design name: ``residual_amplitude`` [m], ``angle_error`` [rad], ``peak_voltage``
[V], ``peak_current`` [A], ``peak_torque`` [N m], ``within_limits``, ``verified`` and the ``verdict`` on both
scenes, the high-fidelity figures, a shaped design's tuning, and for the optimal slew its solver figures; and the
``insensitivity`` curves), ``Comparison.write(out)`` writes the CSV files and figures.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.dynamics import build_model
from model.scene import Scene
from model.simulate import DriveSignal
from ocp.bands import Insensitivity, compile_mode, insensitivity_curve, insensitivity_residual
from ocp.baselines import BASELINES, baselines
from ocp.parallel import ForkedMap, fork_map
from ocp.report import design_figures, plot_comparison, plot_insensitivity, write_summary
from ocp.slew_result import SlewResult
from ocp.verify import Verification, high_fidelity, verify

DESIGNS = BASELINES + ("optimal",)
INSENSITIVITY_POINTS = 11
"""Values of the uncertain field on the main job's insensitivity curve, besides its nominal
(``ocp.bands.curve_values``): an 8 % step of EI over 0.64..1.44, 4 % of the frequency: the curves' shape, not the
widths to the percent; 21 points took 7 min of the default scene's main job on the loaded 2-core machine;
``--insensitivity-points`` takes more."""
log = logging.getLogger(__name__)


@dataclass(eq=False)
class Design:
    """One verified design: its drive signal, the verification on the scene and on the high-fidelity scene, and
    their verdicts against the request (``ocp.verify.Verification.verdict``: the same for every design; the
    solver's status is part of the optimal design's). ``within_limits`` is the scene's limit verdict; ``tuning``
    the shaper's design mode ({"shaper_frequency_hz", "shaper_damping"}) of a shaped baseline."""

    name: str
    signal: DriveSignal
    same: Verification
    high_fidelity: Verification
    verdicts: dict
    tuning: dict

    @property
    def within_limits(self) -> bool:
        return self.verdicts["same"].limits.within_limits

    @property
    def verified(self) -> bool:
        """Did what was asked, re-simulated on the scene and on the high-fidelity scene."""
        return all(v.ok for v in self.verdicts.values())

    @property
    def verdict_failure(self) -> str:
        return "; ".join(f"{'high fidelity' if k == 'high_fidelity' else 'scene'}: {v.reason}"
                         for k, v in self.verdicts.items() if not v.ok)

    def entry(self) -> dict:
        s, h = self.same, self.high_fidelity
        return {"residual_amplitude": s.metrics.residual_amplitude, "angle_error": s.metrics.angle_error_T,
                "peak_voltage": s.peak_voltage, "peak_current": s.peak_current, "peak_torque": s.peak_torque,
                "within_limits": bool(self.within_limits), "verified": self.verified,
                "verdict_failure": self.verdict_failure, **self.tuning,
                "high_fidelity_residual_amplitude": h.metrics.residual_amplitude,
                "high_fidelity_angle_error": h.metrics.angle_error_T,
                "high_fidelity": h.to_dict(), "model": s.to_dict(),
                "verdict": {k: v.to_dict() for k, v in self.verdicts.items()}}


@dataclass(eq=False)
class Comparison:
    """The designs of one slew request (ordered as ``DESIGNS``), the optimal ``SlewResult`` and the scenes;
    ``written``: the designs whose files are in the folder ``written_to`` already (``check_baselines``'s ``out``)."""

    scene: Scene
    hifi: Scene
    theta_T: float
    T: float
    vmax: float | None
    imax: float | None
    designs: dict
    result: SlewResult
    insensitivity: Insensitivity | None = None
    written_to: Path | None = None
    written: tuple[str, ...] = ()

    @property
    def input_column(self) -> str:
        return input_column(self.scene)

    def residual(self, name: str, which: str = "same") -> float:
        d = self.designs[name]
        return (d.same if which == "same" else d.high_fidelity).metrics.residual_amplitude

    @property
    def optimal_beats_rigid(self) -> bool:
        """A slew is only "optimal" after verification: does it leave less than the rigid design?"""
        return self.residual("optimal") < self.residual("rigid")

    def summary(self) -> dict:
        s = self.scene
        out = {"scene": s.name, "level": s.model.level, "drive": s.drive.kind,
               "angle_deg": math.degrees(self.theta_T), "time": self.T, "vmax": self.vmax, "imax": self.imax,
               "high_fidelity_scene": {"modes": self.hifi.model.modes, "shortening": self.hifi.model.shortening}}
        for name, d in self.designs.items():
            out[name] = d.entry()
        opt = out["optimal"]
        opt.update(self.result.to_dict())
        opt.pop("same", None)
        opt["verified_better_than_rigid"] = bool(self.optimal_beats_rigid)
        if self.insensitivity is not None:
            out["insensitivity"] = self.insensitivity.to_dict()
        for name in self.designs:
            for which in ("same", "high_fidelity"):
                rigid = self.residual("rigid", which)
                out[name][f"{which}_residual_fraction_of_rigid"] = (self.residual(name, which) / rigid
                                                                   if rigid > 0 else None)
        return out

    def write(self, out: str | Path, figures: bool = True, skip: tuple[str, ...] = ()) -> Path:
        """Every design's files (``write_design``; ``skip``: designs written there already, as are ``written``
        when ``out`` is ``written_to``), the figures ``comparison.png`` and ``insensitivity.png``, and
        ``summary.json``; the files two at a time (fork_map)."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if self.written_to is not None and out.resolve() == Path(self.written_to).resolve():
            skip = (*skip, *self.written)
        jobs = [functools.partial(write_design, out, name, d.signal,
                                  {"model": d.same, "high-fidelity": d.high_fidelity}, self.T, self.theta_T,
                                  self.input_column, figures)
                for name, d in self.designs.items() if name not in skip]
        if figures:
            jobs.append(functools.partial(plot_comparison, out / "comparison.png",
                                          {n: d.same for n, d in self.designs.items()}, self.T,
                                          "V" if self.input_column == "voltage" else "N m"))
            if self.insensitivity is not None:
                jobs.append(functools.partial(plot_insensitivity, out / "insensitivity.png", self.insensitivity))
        fork_map(lambda job: job(), jobs)
        write_summary(out / "summary.json", self.summary())
        return out

    def table(self) -> str:
        """The comparison table printed by ``flexarm slew``."""
        unit = "V" if self.input_column == "voltage" else "N m"
        r = self.result
        lines = [f"slew of {math.degrees(self.theta_T):g} deg in {self.T:g} s on {self.scene.name} "
                 f"({self.scene.drive.kind} drive, limits {self.vmax} {unit}, {self.imax} A); high fidelity: "
                 f"{self.hifi.model.modes} modes, {self.hifi.model.shortening} shortening",
                 f"  {'design':<8} {'residual [m]':>13} {'% of rigid':>10} {'hifi res. [m]':>13} {'% of rigid':>10} "
                 f"{'angle err':>10} {'peak ' + unit:>9} {'peak A':>8} {'limits':>7} {'verified':>8}"]
        for name, d in self.designs.items():
            e = d.entry()
            pk = e["peak_voltage"] if self.input_column == "voltage" else e["peak_torque"]
            cur = "-" if e["peak_current"] is None else f"{e['peak_current']:.4g}"
            pct = [100 * self.residual(name, w) / max(self.residual("rigid", w), 1e-300)
                   for w in ("same", "high_fidelity")]
            lines.append(f"  {name:<8} {e['residual_amplitude']:>13.4g} {pct[0]:>10.3g} "
                         f"{e['high_fidelity_residual_amplitude']:>13.4g} {pct[1]:>10.3g} {e['angle_error']:>10.2g} "
                         f"{pk:>9.4g} {cur:>8} {'ok' if e['within_limits'] else 'BROKEN':>7} "
                         f"{'yes' if d.verified else 'NO':>8}")
        lines.append(f"  optimal: {r.solver} {r.status}, {r.iterations} iterations, {r.solve_time_s:.3g} s "
                     f"(K = {r.K}, {r.scheme} degree {r.degree}, electrical pole {r.electrical}"
                     + (f", robust over {r.robust}" if r.robust else "") + ")"
                     + ("" if r.mesh_resolved else "; MESH UNDER-RESOLVED") + (f"; {r.note}" if r.note else ""))
        if r.minimum_time:
            mt = r.minimum_time
            lines.append(f"  minimum time {mt['T']:.4g} s; rigid-body bound {mt['rigid_bound']:.4g} s; the rigid "
                         f"bang-bang through ZVD {mt.get('zvd_shaped_bang_bang', math.nan):.4g} s, through EI "
                         f"{mt.get('ei_shaped_bang_bang', math.nan):.4g} s"
                         + (f"; the shortest T leaving <= {mt['residual_max']:.3g} m on the band checks of the "
                            "scene and the high-fidelity scene" if "residual_max" in mt else ""))
        if r.band_check:
            lines.append("  band check of the optimal design: worst residual " + ", ".join(
                f"{c.worst:.3g} m on the {'high-fidelity scene' if k == 'high_fidelity' else 'scene'} "
                f"({c.residual.size} points)" for k, c in r.band_check.items()))
        for name, d in self.designs.items():
            if not d.verified:
                lines.append(f"  {name} not verified: {d.verdict_failure}")
        return "\n".join(lines)


@dataclass(frozen=True, eq=False)
class BaselineChecks:
    """The baselines of a request verified (``check_baselines``): {name: Design} in BASELINES order, their
    insensitivity residuals {name: (points,) [m]} (None without a curve; ``compare_slews`` draws the curve), and
    the folder their files were written to with the names of those written there (``check_baselines``'s ``out``;
    None and ())."""

    designs: dict
    residual: dict | None
    out: Path | None = None
    written: tuple[str, ...] = ()


def insensitivity_band(robust: dict | None) -> tuple[str, float, float] | None:
    """The (field, lo, hi) of the insensitivity curves: a robust band's first field, else None (the default,
    ``ocp.bands.INSENSITIVITY_BAND`` of EI)."""
    return next(((f, lo, hi) for f, (lo, hi) in robust.items()), None) if robust else None


def check_baselines(scene: Scene, theta_T: float, T: float, vmax, imax,
                    insensitivity_points: int = INSENSITIVITY_POINTS, band: tuple | None = None,
                    slew: SlewResult | None = None, rigid_from_slew: bool = False,
                    out: Path | None = None) -> BaselineChecks:
    """Verify the baselines of the request (``ocp.baselines.baselines``) on the scene and on its high-fidelity
    version, two designs at a time (``ocp.parallel.fork_map``), and with ``insensitivity_points`` > 0 their
    residual at that many values of ``band`` (``insensitivity_band``; ``ocp.bands.insensitivity``). ``slew``: a
    verified optimal slew of the same request, whose verification of the rigid design (its yardstick) is reused.
    ``rigid_from_slew`` True leaves the rigid design's verifications to ``compare_slews`` (its Design's ``same``
    and ``high_fidelity`` None, its verdicts {}), which takes the optimal slew's own of the same signal
    (``flexarm slew`` checks the baselines while the slew, which verifies the rigid design too, is solved, and
    writes the rigid design's files with its own: ``slew_rigid_runs``). ``out``: each design's files
    (``write_design``) are written there as soon as it is verified."""
    work = _BaselineWork(scene, theta_T, T, vmax, imax, insensitivity_points, band, slew, rigid_from_slew, out)
    return work.checks(fork_map(work.job, work.items))


class BegunBaselines:
    """``check_baselines`` (the same arguments but ``slew``) begun at construction in a forked child, one design a
    job (its verifications, its insensitivity residual, its files): ``result()`` joins in, the caller's process
    taking the jobs the child has not begun (``ocp.parallel.ForkedMap``), and returns the BaselineChecks;
    ``cancel()`` stops the child. ``flexarm slew`` begins them before it solves the optimal slew and joins in
    when its own design is verified and written, so that the two cores finish together."""

    def __init__(self, scene: Scene, theta_T: float, T: float, vmax, imax,
                 insensitivity_points: int = INSENSITIVITY_POINTS, band: tuple | None = None,
                 rigid_from_slew: bool = False, out: Path | None = None):
        self._work = _BaselineWork(scene, theta_T, T, vmax, imax, insensitivity_points, band, None,
                                   rigid_from_slew, out)
        self._map = ForkedMap(self._work.job, self._work.items)

    def result(self) -> BaselineChecks:
        return self._work.checks(self._map.result())

    def cancel(self) -> None:
        self._map.cancel()

    @property
    def rigid_signal(self) -> DriveSignal:
        return self._work.shaped["rigid"].signal


class _BaselineWork:
    """The jobs of ``check_baselines``: ``job(baseline)`` -> (Design, insensitivity residual or None, written),
    one for each of ``items``; ``checks`` makes the BaselineChecks of their results."""

    def __init__(self, scene, theta_T, T, vmax, imax, insensitivity_points, band, slew, rigid_from_slew, out):
        self.scene, self.theta_T, self.T, self.vmax, self.imax = scene, theta_T, T, vmax, imax
        self.slew, self.rigid_from_slew, self.out, self.band = slew, rigid_from_slew, out, band
        self.points = insensitivity_points if insensitivity_points and not scene.model.rigid else 0
        self.hifi = high_fidelity(scene)
        self.shaped = baselines(scene, theta_T, T, vmax, imax)
        self.compiled = compile_mode(build_model(scene), (len(self.shaped) + 1) * (1 + insensitivity_points))
        # the rigid design's job is the shortest without its checks: last, so that the processes sharing the jobs
        # finish together
        self.items = sorted(self.shaped.values(), key=lambda b: b.name == "rigid" and rigid_from_slew)
        log.info(f"verifying the {', '.join(self.shaped)} designs on the scene and on the high-fidelity scene"
                 + (f", each at {self.points} values of the uncertain field and its nominal" if self.points else ""))

    def job(self, b) -> tuple:
        scene, T, theta_T, slew = self.scene, self.T, self.theta_T, self.slew
        reuse = b.name == "rigid" and slew is not None and _same_signal(slew.rigid_signal, b.signal)
        known = slew.rigid_verification if reuse else {}
        if b.name == "rigid" and self.rigid_from_slew and not reuse:
            design = Design(b.name, b.signal, None, None, {}, b.tuning)
        else:
            runs = {"same": known.get("same") or verify(scene, b.signal, T, theta_T, compiled=self.compiled),
                    "high_fidelity": known.get("high_fidelity") or verify(self.hifi, b.signal, T, theta_T)}
            design = _design(b.name, b.signal, runs, self.vmax, self.imax, b.tuning)
        written = self.out is not None and design.same is not None
        if written:
            write_design(self.out, b.name, b.signal, {"model": design.same, "high-fidelity": design.high_fidelity},
                         T, theta_T, input_column(scene))
        residual = (insensitivity_residual(scene, b.signal, T, theta_T, self.band, self.points,
                                           design.same.metrics.residual_amplitude if design.same else None)
                    if self.points else None)
        return design, residual, written

    def checks(self, done: list) -> BaselineChecks:
        by_name = {b.name: result for b, result in zip(self.items, done)}
        designs = {name: by_name[name][0] for name in self.shaped}
        residual = {name: by_name[name][1] for name in self.shaped} if self.points else None
        return BaselineChecks(designs, residual, self.out, tuple(n for n in self.shaped if by_name[n][2]))


def compare_slews(scene: Scene, theta_T: float, T: float, vmax, imax, result: SlewResult,
                  insensitivity_points: int = INSENSITIVITY_POINTS,
                  checked: BaselineChecks | BegunBaselines | None = None) -> Comparison:
    """The baselines of the request (``check_baselines``, or ``checked`` when they were checked already or are
    being checked, ``BegunBaselines`` during the optimal solve, joined after the optimal design's own curve) with the (already verified) optimal ``result``; with ``insensitivity_points`` > 0 every design's
    residual over the robust band's first field (default: EI over the first frequency +-20 %,
    ``ocp.bands.insensitivity``) at that many values."""
    vmax, imax = result.vmax, result.imax
    band = insensitivity_band(result.robust)
    own = None
    if insensitivity_points and not scene.model.rigid:
        log.info("insensitivity: the optimal design")
        own = insensitivity_residual(scene, result.signal, T, theta_T, band, insensitivity_points,
                                     result.verification["same"].metrics.residual_amplitude)
    if isinstance(checked, BegunBaselines):
        checked = checked.result()
    if checked is None:
        checked = check_baselines(scene, theta_T, T, vmax, imax, insensitivity_points, band, result)
    v = result.verification
    designs = {**checked.designs,
               "optimal": Design("optimal", result.signal, v["same"], v["high_fidelity"], result.verdicts, {})}
    rigid = designs.get("rigid")
    if rigid is not None and rigid.same is None:      # left to here (check_baselines)
        runs = slew_rigid_runs(result, rigid.signal) or {
            "model": verify(scene, rigid.signal, T, theta_T),
            "high-fidelity": verify(high_fidelity(scene), rigid.signal, T, theta_T)}
        designs["rigid"] = _design("rigid", rigid.signal, {"same": runs["model"], "high_fidelity":
                                                           runs["high-fidelity"]}, vmax, imax, rigid.tuning)
    curve = None
    if checked.residual is not None:
        curve = insensitivity_curve(scene, {**checked.residual, "optimal": own},
                                    designs["rigid"].same.metrics.residual_amplitude, band, insensitivity_points,
                                    {name: d.same.metrics.residual_amplitude for name, d in designs.items()})
    return Comparison(scene, high_fidelity(scene), theta_T, T, vmax, imax, designs, result, curve, checked.out,
                      checked.written)


def slew_rigid_runs(result: SlewResult, signal: DriveSignal) -> dict | None:
    """The optimal slew's own verifications of the rigid design, as ``write_design``'s ``runs``, when that design
    is ``signal`` (the baselines' rigid design) and was verified on both scenes; else None."""
    known = result.rigid_verification if _same_signal(result.rigid_signal, signal) else {}
    if known.get("same") is None or known.get("high_fidelity") is None:
        return None
    return {"model": known["same"], "high-fidelity": known["high_fidelity"]}


def _design(name: str, signal: DriveSignal, runs: dict, vmax, imax, tuning: dict) -> Design:
    """A Design from its verifications ({"same": ..., "high_fidelity": ... or absent}), each judged."""
    return Design(name, signal, runs["same"], runs.get("high_fidelity"),
                  {k: v.verdict(vmax, imax) for k, v in runs.items()}, tuning)


def input_column(scene: Scene) -> str:
    """The drive input's column in the output files: "voltage", or "torque" (a torque or an angle drive)."""
    return "voltage" if scene.drive.kind == "voltage" else "torque"


def write_design(out: Path, name: str, signal: DriveSignal, runs: dict, T: float, theta_T: float, column: str,
                 figures: bool = True) -> None:
    """One verified design's files in ``out``: ``<name>_input.csv`` (``write_input_csv``, header ``t,<column>``),
    ``<name>_trajectory.csv`` and ``<name>_trajectory_hifi.csv`` (``runs`` = {"model": Verification on the scene,
    "high-fidelity": on the high-fidelity scene}) and with ``figures`` the folder ``<name>_figures``."""
    out.mkdir(parents=True, exist_ok=True)
    write_input_csv(out / f"{name}_input.csv", signal, T, column)
    runs["model"].trajectory.to_csv(out / f"{name}_trajectory.csv")
    runs["high-fidelity"].trajectory.to_csv(out / f"{name}_trajectory_hifi.csv")
    if figures:
        design_figures(out / f"{name}_figures", signal, runs, T, theta_T)


def _same_signal(a: DriveSignal | None, b: DriveSignal) -> bool:
    return a is not None and a.hold == b.hold and np.array_equal(a.t, b.t) and np.array_equal(a.values, b.values)


def write_input_csv(path: Path, signal: DriveSignal, T: float, column: str, dt: float = 1e-3) -> None:
    """The drive on a grid of step <= dt [s] plus every sample (exact for a linear hold; a zoh signal gets
    the pair of values at each jump), header ``t,<column>``."""
    grid = np.linspace(0.0, T, int(math.ceil(T / dt - 1e-9)) + 1)
    if signal.hold == "zoh":
        jumps = signal.t[(signal.t > 0) & (signal.t <= T)]
        t = np.r_[grid, jumps, jumps]
        left = np.r_[np.zeros(grid.size), np.ones(jumps.size), np.zeros(jumps.size)]
        order = np.lexsort((-left, t))
        t, left = t[order], left[order]
        values = signal(t)[:, 0]
        idx = np.clip(np.searchsorted(signal.t, t, side="left") - 1, 0, signal.t.size - 1)
        values = np.where(left > 0, signal.values[idx, 0], values)
    else:
        t = np.unique(np.r_[grid, signal.t[signal.t <= T]])
        values = signal(t)[:, 0]
        jumps = signal.t[1:][np.diff(signal.t) == 0]
        for b in jumps:        # keep a jump sharp: left and right values at the same time
            k = np.flatnonzero(signal.t == b)
            t = np.r_[t, b]
            values = np.r_[values, signal.values[k[0], 0]]
        order = np.argsort(t, kind="stable")
        t, values = t[order], values[order]
    DriveSignal(t, values[:, None], hold="linear", names=(column,)).to_csv(path)
