"""The ``flexarm`` command line. It parses arguments, calls model/ and ocp/, and writes one output folder.

Every error a user can cause ends in one line ``flexarm: error: ...`` and exit status 2; no traceback. A bad
command-line value is refused before any work as ``flexarm: error: <option> = <value>: <reason>``: fixed ranges by
the argparse types of ``ocp.cli_options``, ranges that depend on the scene or on other options by its ``CHECKS``,
run by ``main`` before the command. Limits: ``--vmax`` bounds the drive's input, the voltage [V] of a voltage
drive or the hub torque [N m] of a torque drive; ``--imax`` [A] exists for a voltage drive only (a torque drive
has no motor circuit in its model), and an angle drive takes no limit.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

from model.analysis import describe
from model.dynamics import build_model
from model.compiled import NotCached, cached_only
from model.errors import FlexarmError, InputError
from model.scene import DEFAULT_SCENE, load_scene, preset_names
from model.fidelity import resolve_fidelity
from model.simulate import DriveSignal, compile_ahead, simulate
from ocp.cli_options import (ACCEL_FRACTION, ANGLE_DEG, ATOL, CHECKS, CURVE_POINTS, DEFAULT_TIME, DEGREE, INTERVALS,
                             LIMIT, POSITIVE_TIME, RESIDUAL, RTOL, T_END, TIME, Parser)
from ocp.bands import compile_band_ahead
from ocp.collocation import FATROP_MAX_VARIABLES, MAX_K, SOLVERS
from ocp.comparison import (INSENSITIVITY_POINTS, BegunBaselines, compare_slews, input_column, insensitivity_band,
                             slew_rigid_runs, write_design)
from ocp.identify_cli import add_identify_parser
from ocp.inverse import enforce_limits, resolve_limits, rigid_design
from ocp.parallel import Forked
from ocp.profiles import PROFILE_KINDS, make_profile
from ocp.report import design_figures, write_summary
from ocp.slew import optimal_slew, verified_minimum_time
from ocp.slew_setup import robust_band
from ocp.study import load_study
from ocp.study_results import read_results
from ocp.study_run import run_study
from ocp.verify import high_fidelity, verify


def _cmd_presets(args) -> int:
    print("\n".join(preset_names()))
    return 0


def _resolved(scene, theta_T: float = math.radians(45.0), T: float = 4.0, signal=None, t_end=None,
              announce: bool = True):
    """A scene with ``fidelity = "auto"`` made concrete for its input (default: the rigid design of theta_T [rad]
    in T [s], over 2 T), the choice printed when ``announce``; other scenes unchanged.
    Returns (scene, FidelityChoice or None)."""
    if not scene.model.auto:
        return scene, None
    if signal is None:
        signal = rigid_design(scene, make_profile("cycloidal", theta_T, T)).signal
    scene, choice = resolve_fidelity(scene, signal, 2 * T if t_end is None else t_end)
    if announce:
        print(choice.summary)
    return scene, choice


def _cmd_show(args) -> int:
    scene, choice = _resolved(load_scene(args.scene), announce=not args.json)
    info = describe(scene)
    if choice is not None:
        info["fidelity"] = choice.to_dict()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"scene {info['name']} ({info['level']}, {info['scene']['drive']['kind']} drive)")
    for table, values in info["scene"].items():
        print(f"  [{table}] " + ", ".join(f"{k} = {v}" for k, v in values.items()))
    print(f"total rigid inertia about the hub axis: {info['inertia_total']:.6g} kg m^2")
    if info["modes"]:
        print(f"  {'mode':>4} {'P':>10} {'hub-locked rad/s':>17} {'Hz':>9} {'coupled rad/s':>14} {'Hz':>9}")
        for m in info["modes"]:
            print(f"  {m['mode']:>4} {m['P']:>10.6f} {m['omega_rad_s']:>17.4f} {m['f_hz']:>9.4f} "
                  f"{m['coupled_omega_rad_s']:>14.4f} {m['coupled_f_hz']:>9.4f}")
    return 0


def _cmd_simulate(args) -> int:
    scene = load_scene(args.scene)
    if args.input is None:   # the built-in manoeuvre: the rigid design of the electromechanical paper's slew
        signal = rigid_design(scene, make_profile("cycloidal", np.radians(45.0), 4.0)).signal
        print("no --input: simulating the rigid inverse-dynamics design of 45 deg in 4 s (cycloidal)")
    else:
        signal = DriveSignal.from_csv(args.input, scene.drive.kind, hold=args.hold)
    t_end = args.t_end if args.t_end is not None else 2 * max(float(signal.t[-1]), 1e-3)
    scene, choice = _resolved(scene, signal=signal, t_end=t_end)
    traj = simulate(scene, signal, t_end, rtol=args.rtol, atol=args.atol, method=args.method,
                    stop_when_diverged=not args.no_stop)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    traj.to_csv(out / "trajectory.csv")
    summary = {"scene": scene.name, "level": scene.model.level, "modes": scene.model.modes, **traj.to_dict()}
    if choice is not None:
        summary["fidelity"] = choice.to_dict()
    for warning in traj.warnings:
        print(f"flexarm: warning: {warning}", file=sys.stderr)
    for name in ("theta", "tip_deflection", "current"):
        if name in traj.state_names + traj.output_names:
            summary[f"final_{name}"] = float(traj[name][-1])
            summary[f"peak_abs_{name}"] = float(np.max(np.abs(traj[name])))
    write_summary(out / "summary.json", summary)
    print(f"simulated {scene.name} to t = {traj.t[-1]:g} s: {traj.message}; wrote {out}/trajectory.csv, summary.json")
    if not traj.success:
        print(f"flexarm: error: simulation failed: {traj.message}", file=sys.stderr)
    return 0 if traj.success else 1


def _cmd_design(args) -> int:
    scene = load_scene(args.scene)
    kw = {} if args.accel_fraction is None else {"accel_fraction": args.accel_fraction}
    profile = make_profile(args.profile, np.radians(args.angle_deg), args.time, **kw)
    vmax = scene.limits.vmax if args.vmax is None else args.vmax
    imax = scene.limits.imax if args.imax is None else args.imax
    design = rigid_design(scene, profile, dt=args.dt)
    enforce_limits(scene, design, vmax, imax)
    scene, _ = _resolved(scene, signal=design.signal, t_end=2 * profile.T)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    design.signal.to_csv(out / "input.csv")
    sim = {"rtol": args.rtol, "atol": args.atol}
    runs = {"flexible": verify(scene, design.signal, profile.T, profile.theta_T, **sim)}
    runs["flexible"].trajectory.to_csv(out / "trajectory.csv")
    if scene.drive.kind != "angle":     # a prescribed hub angle has no rigid model: it is the profile itself
        runs["rigid"] = verify(scene.with_model(rigid=True), design.signal, profile.T, profile.theta_T, **sim)
        runs["rigid"].trajectory.to_csv(out / "trajectory_rigid.csv")
    design_figures(out, design.signal, runs, profile.T, profile.theta_T)
    flex, rigid = runs["flexible"], runs.get("rigid")
    verdict = flex.verdict(vmax, imax)
    summary = {"scene": scene.name, "level": scene.model.level, "drive": scene.drive.kind,
               "profile": profile.kind, "angle_deg": args.angle_deg, "time": profile.T, "dt": args.dt,
               "vmax": vmax, "imax": imax, **design.to_dict(), **flex.metrics.to_dict(),
               "rigid_final_angle_error": None if rigid is None else rigid.metrics.final_angle_error,
               "success": all(v.success for v in runs.values()), "within_limits": verdict.limits.within_limits,
               "verified": verdict.ok, "verdict": verdict.to_dict(),
               "flexible": flex.to_dict(), "rigid": None if rigid is None else rigid.to_dict()}
    write_summary(out / "summary.json", summary)
    _print_design_table(summary, runs)
    print(f"wrote {out}/input.csv, trajectory.csv, summary.json and figures")
    if not verdict.ok:
        raise FlexarmError(f"the design failed its verdict on the flexible model: {verdict.reason}")
    return 0 if summary["success"] else 1


def _print_design_table(summary: dict, runs: dict) -> None:
    print(f"{summary['profile']} slew of {summary['angle_deg']:g} deg in {summary['time']:g} s on "
          f"{summary['scene']} ({summary['drive']} drive)")
    print("  rigid design: " + ", ".join(f"{k} = {summary[k]:.4g}" for k in ("peak_voltage", "peak_current",
                                                                          "peak_torque") if summary[k] is not None))
    rows = ("final_angle_error", "peak_tip_deflection", "residual_amplitude", "residual_frequency_hz",
            "current_residual_frequency_hz", "theta_rest")
    print(f"  {'':<30}" + "".join(f"{label:>14}" for label in runs))
    for row in rows:
        cells = [getattr(v.metrics, row) for v in runs.values()]
        print(f"  {row:<30}" + "".join(f"{'-':>14}" if c is None else f"{c:>14.6g}" for c in cells))


def _show_progress(enabled: bool = True) -> None:
    """The INFO messages of ocp (the long steps of a slew) on stderr, each with the seconds since the start
    (``enabled`` False: none)."""
    start = time.perf_counter()

    class Elapsed(logging.Formatter):
        def format(self, record):
            return f"flexarm: [{time.perf_counter() - start:7.1f} s] {record.getMessage()}"

    logger = logging.getLogger("ocp")
    for old in [h for h in logger.handlers if getattr(h, "flexarm_progress", False)]:
        logger.removeHandler(old)      # one progress line a message when main() runs again in one process
    if not enabled:
        return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(Elapsed())
    handler.flexarm_progress = True
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)


def _cmd_slew(args) -> int:
    _show_progress(not args.quiet)
    scene = load_scene(args.scene)
    theta_T = np.radians(args.angle_deg)
    vmax, imax = resolve_limits(scene, args.vmax, args.imax)
    compiled = {"auto": "auto", "yes": True, "no": False}[args.compile]
    scene, _ = _resolved(scene, theta_T, DEFAULT_TIME if args.minimum_time else args.time)
    checked = compiling = None
    written = ()
    # once here, before any fork: every forked check inherits the models (the high-fidelity one 0.6 s a process)
    build_model(scene)
    hifi = build_model(high_fidelity(scene))
    try:
        if not args.minimum_time:
            # the baselines do not depend on the optimal design: checked and written on the other core while it is
            # solved, this process joining in when its own design is done (the rigid design's checks are the
            # slew's own)
            checked = BegunBaselines(scene, theta_T, args.time, vmax, imax, args.insensitivity_points,
                                     insensitivity_band(robust_band(scene, args.robust)), rigid_from_slew=True,
                                     out=Path(args.out))
        compiling = _checks_code(scene, hifi, args.insensitivity_points)
        if args.minimum_time:
            result = verified_minimum_time(scene, theta_T, vmax, imax, robust=args.robust,
                                           residual_max=args.residual_max, K=args.K,
                                           degree=args.degree or 3, scheme=args.scheme, solver=args.solver,
                                           compiled=compiled)
        else:
            result = optimal_slew(scene, theta_T, args.time, vmax, imax, K=args.K, degree=args.degree,
                                  scheme=args.scheme, solver=args.solver, robust=args.robust, hold=args.hold,
                                  compiled=compiled)
            v = result.verification             # its files are written while the baselines are checked
            write_design(Path(args.out), "optimal", result.signal,
                         {"model": v["same"], "high-fidelity": v["high_fidelity"]}, result.T, theta_T,
                         input_column(scene))
            written = ("optimal",)
            rigid = slew_rigid_runs(result, checked.rigid_signal)      # and the rigid design's, which it verified
            if rigid is not None:
                write_design(Path(args.out), "rigid", checked.rigid_signal, rigid, result.T, theta_T,
                             input_column(scene))
                written += ("rigid",)
        comparison = compare_slews(scene, theta_T, result.T, vmax, imax, result, args.insensitivity_points, checked)
        if compiling is not None:
            compiling.result()
    except BaseException:
        for job in (checked, compiling):
            if job is not None:
                job.cancel()
        raise
    out = comparison.write(args.out, skip=written)
    print(comparison.table())
    if not comparison.optimal_beats_rigid:
        print("  WARNING: re-simulated, the optimal input leaves MORE residual vibration than the rigid design "
              "(the collocation mesh does not resolve the model's modes); do not use it", file=sys.stderr)
    print(f"wrote {out}/summary.json, <name>_input.csv, trajectories and figures")
    if not result.verified:
        raise FlexarmError(f"the optimal design failed its verdict: {result.verdict_failure}")
    return 0


def _checks_code(scene, hifi, points: int) -> Forked | None:
    """The compiled code of the slew's checks (the high-fidelity model ``hifi``'s, the insensitivity curve's of
    ``points``), loaded here when all of it is cached, so that every forked check inherits it (None); else compiled
    in a forked process beside the solve, each library once (a fresh machine; ``result()`` waits for it)."""
    def load():
        compile_ahead(hifi)
        if points and not scene.model.rigid:
            compile_band_ahead(scene, points)
    try:
        with cached_only():
            load()
        return None
    except NotCached:
        return Forked(load)


def _cmd_study(args) -> int:
    """The ``flexarm study`` command: prints one summary line; exit 0 if every case is ok, 1 if some failed."""
    if args.dask is not None and args.workers is not None:
        raise InputError("--workers and --dask exclude each other (a Dask cluster sizes itself)")
    study = load_study(args.study)
    run = run_study(study, args.out, workers=args.workers, dask=args.dask, progress=not args.quiet,
                    figures=not args.no_figures, max_cases=args.max_cases, retry_failed=args.retry_failed)
    rows = read_results(run.results)
    failed = sum(r["status"] == "failed" for r in rows)
    print(f"study {study.name}: {run.total} cases, {run.skipped} already done, {run.computed} computed "
          f"({run.failed} failed) in {run.wall_time_s:.1f} s with {run.executor}; {failed} failed in all; "
          f"wrote {run.results}")
    return 1 if failed else 0


# ---- the parser -------------------------------------------------------------------------------------------------

def _add_tolerances(parser) -> None:
    parser.add_argument("--rtol", type=RTOL, default=1e-8, help="integrator relative tolerance (default 1e-8)")
    parser.add_argument("--atol", type=ATOL, default=1e-10, help="integrator absolute tolerance (default 1e-10)")


def _add_slew_request(parser) -> None:
    """The arguments every slew command shares: scene, angle, time and the drive limits."""
    parser.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="preset name or scene file")
    parser.add_argument("--angle-deg", type=ANGLE_DEG, default=45.0,
                        help="slew angle theta_T [deg], either sign, 1e-3 <= |theta_T| <= 3600 (default 45)")
    parser.add_argument("--time", type=TIME, default=None, help="slew time T [s], 1e-3 .. 500 (default 4)")
    parser.add_argument("--vmax", type=LIMIT, help="input limit: voltage [V], or hub torque [N m] for a torque drive "
                                                   "(default: the scene's)")
    parser.add_argument("--imax", type=LIMIT, help="current limit [A], voltage drives only (default: the scene's)")


def _add_study_parser(subparsers) -> None:
    """Add ``flexarm study STUDY.toml --out DIR [--workers N] [--dask ADDRESS | --dask local:N]``."""
    p = subparsers.add_parser("study", help="run a batch parameter study (resumable)",
                              description="Run a parameter study file; results stream to DIR/results.csv and a "
                                          "rerun with the same DIR skips finished cases.")
    p.add_argument("study", help="study file (TOML)")
    p.add_argument("--out", required=True, help="output folder (results.csv, study.json, figures/)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: the number of cores; 1 = serial in this process)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help='a Dask scheduler address (tcp://host:8786), or "local:N" to start a LocalCluster of N workers')
    p.add_argument("--max-cases", type=int, default=None, help="stop after this many new cases (rerun to resume)")
    p.add_argument("--retry-failed", action="store_true", help="rerun cases recorded as failed")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_study)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="flexarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("presets", help="list the built-in scenes").set_defaults(func=_cmd_presets)
    show = sub.add_parser("show", help="print a scene and its derived figures")
    show.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="preset name or scene file")
    show.add_argument("--json", action="store_true", help="print one JSON object")
    show.set_defaults(func=_cmd_show)
    sim = sub.add_parser("simulate", help="simulate a scene under a drive signal from a CSV file")
    sim.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="preset name or scene file")
    sim.add_argument("--input", help="CSV with header: t and voltage | torque | theta,theta_dot,theta_ddot "
                     "(default: the rigid design of 45 deg in 4 s)")
    sim.add_argument("--t-end", type=T_END, help="end time [s], 1e-3 .. 1000 (default: twice the input's last "
                                                 "sample time)")
    sim.add_argument("--out", default="flexarm-out/simulate", help="output folder (default flexarm-out/simulate)")
    sim.add_argument("--hold", choices=("linear", "zoh"), default="linear",
                     help="interpolation between the --input samples")
    sim.add_argument("--method", choices=("cvodes", "adams", "idas"), default="cvodes")
    sim.add_argument("--no-stop", action="store_true",
                     help="integrate on after the arm leaves its model by a wide margin (a slope past 90 deg or a "
                          "tip deflection longer than the arm; by default the run stops there with a warning)")
    _add_tolerances(sim)
    sim.set_defaults(func=_cmd_simulate)
    des = sub.add_parser("design", help="rigid inverse-dynamics design of a slew, verified on the flexible and rigid "
                                        "models over [0, 2T]")
    _add_slew_request(des)
    des.add_argument("--profile", choices=PROFILE_KINDS, default="cycloidal")
    des.add_argument("--accel-fraction", type=ACCEL_FRACTION,
                     help="acceleration fraction of the trapezoidal profile, 0 < f <= 0.5")
    des.add_argument("--dt", type=POSITIVE_TIME, default=1e-3,
                     help="sample step of input.csv [s], T/1e6 .. T (default 1 ms)")
    des.add_argument("--out", required=True, help="output folder")
    _add_tolerances(des)
    des.set_defaults(func=_cmd_design)
    sl = sub.add_parser("slew", help="optimal slew (direct collocation) against rigid, ZV, ZVD and EI designs, each "
                                     "verified on the scene and on a higher-fidelity one")
    _add_slew_request(sl)
    sl.add_argument("--robust", help="robust slew over a band of scene fields: FIELD=REL (nominal x (1 +- REL)) or "
                                     "FIELD=LO:HI (nominal x LO .. x HI), comma-separated, e.g. EI=0.64:1.44,"
                                     "payload.mass=0.1 (absolute SI values where the nominal is 0; see ocp/robust.py)")
    sl.add_argument("--K", type=INTERVALS, help="collocation intervals, 20 .. 4000 (default: the first two modes "
                                                "resolved, the first for a robust slew; refined if verification "
                                                "asks)")
    sl.add_argument("--quiet", action="store_true", help="do not print the stages on stderr as they go")
    sl.add_argument("--minimum-time", action="store_true",
                    help="the shortest slew within the limits with no residual vibration (free T); with --robust "
                         "the shortest T at which one input leaves at most --residual-max over the band (a search "
                         "over T of robust slews); the baselines are compared at that time")
    sl.add_argument("--residual-max", type=RESIDUAL, default=None,
                    help="with --minimum-time --robust: the largest residual amplitude [m] allowed anywhere on the "
                         "band's checks on the scene and the high-fidelity scene (default 5 %% of the rigid "
                         "cycloidal design's at its shortest time within the limits)")
    sl.add_argument("--insensitivity-points", type=CURVE_POINTS, default=INSENSITIVITY_POINTS,
                    help="values of the uncertain field (the robust band's first field; else EI over the first "
                         "frequency +-20 %%) on every design's insensitivity curve, evenly spaced, and its nominal "
                         f"value (default {INSENSITIVITY_POINTS}; 0: none)")
    sl.add_argument("--degree", type=DEGREE, default=None,
                    help="collocation degree 1..5 (default: the lowest of 3, 4, 5 that resolves the first two modes "
                         f"with K <= {MAX_K})")
    sl.add_argument("--scheme", choices=("legendre", "radau"), default="legendre",
                    help="collocation points (default legendre)")
    sl.add_argument("--hold", choices=("linear", "zoh"), default="linear", help="input hold (default linear)")
    sl.add_argument("--solver", choices=SOLVERS, default="auto",
                    help=f"NLP solver (default auto: fatrop up to {FATROP_MAX_VARIABLES} NLP variables, Ipopt "
                         "above; Ipopt takes over when fatrop fails or passes 300 s)")
    sl.add_argument("--compile", choices=("auto", "yes", "no"), default="auto",
                    help="compile the NLP's derivatives to C: yes (once per model structure, cached; then solves "
                         "are ~5x faster), no, or auto (when cached or quick to compile; default)")
    sl.add_argument("--out", default="flexarm-out/slew", help="output folder (default flexarm-out/slew)")
    sl.set_defaults(func=_cmd_slew)
    _add_study_parser(sub)
    add_identify_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        CHECKS.get(args.command, lambda _: None)(args)
        return args.func(args)
    except FlexarmError as exc:
        print(f"flexarm: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
