"""The ``flexarm`` command line. It parses arguments, calls model/ and ocp/, and writes one output folder.

Every error a user can cause ends in one line ``flexarm: error: ...`` and exit status 2; no traceback. A bad
command-line value is refused before any work as ``flexarm: error: <option> = <value>: <reason>``: fixed ranges by
the argparse types below (``_value``), ranges that depend on the scene or on other options by ``_check_<command>``,
run by ``main`` before the command. Limits: ``--vmax`` bounds the drive's input, the voltage [V] of a voltage
drive or the hub torque [N m] of a torque drive; ``--imax`` [A] exists for a voltage drive only (a torque drive
has no motor circuit in its model), and an angle drive takes no limit.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import os
import re
import sys
from pathlib import Path

import numpy as np

from model.analysis import describe
from model.errors import FlexarmError, InputError
from model.scene import DEFAULT_SCENE, load_scene, preset_names
from model.fidelity import resolve_fidelity
from model.simulate import DriveSignal, simulate
from ocp.inverse import _check_designable, enforce_limits, rigid_design
from ocp.profiles import PROFILE_KINDS, make_profile
from ocp.report import design_figures, write_summary
from ocp.robust import parse_robust
from ocp.identify_cli import add_identify_parser
from ocp.comparison import INSENSITIVITY_POINTS
from ocp.study import add_study_parser
from ocp.verify import verify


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
    import logging
    import time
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
    from ocp.comparison import compare_slews
    from ocp.slew import optimal_slew, verified_minimum_time
    _show_progress(not args.quiet)
    scene = load_scene(args.scene)
    theta_T = np.radians(args.angle_deg)
    vmax = scene.limits.vmax if args.vmax is None else args.vmax
    imax = scene.limits.imax if args.imax is None else args.imax
    compiled = {"auto": "auto", "yes": True, "no": False}[args.compile]
    if args.minimum_time:
        scene, _ = _resolved(scene, theta_T, DEFAULT_TIME)
        result = verified_minimum_time(scene, theta_T, vmax, imax, robust=args.robust, K=args.K,
                                       degree=args.degree or 3, scheme=args.scheme, solver=args.solver,
                                       compiled=compiled)
    else:
        scene, _ = _resolved(scene, theta_T, args.time)
        result = optimal_slew(scene, theta_T, args.time, vmax, imax, K=args.K, degree=args.degree,
                              scheme=args.scheme, solver=args.solver, robust=args.robust, hold=args.hold,
                              compiled=compiled)
    T = result.T
    comparison = compare_slews(scene, theta_T, T, vmax, imax, result, args.insensitivity_points)
    out = comparison.write(args.out)
    print(comparison.table())
    if not comparison.optimal_beats_rigid:
        print("  WARNING: re-simulated, the optimal input leaves MORE residual vibration than the rigid design "
              "(the collocation mesh does not resolve the model's modes); do not use it", file=sys.stderr)
    print(f"wrote {out}/summary.json, <name>_input.csv, trajectories and figures")
    if not result.verified:
        raise FlexarmError(f"the optimal design failed its verdict: {result.verdict_failure}")
    return 0


# ---- command-line validation ------------------------------------------------------------------------------------

class _Parser(argparse.ArgumentParser):
    """argparse in the house format: an error is one line ``flexarm: error: <option> = <value>: <reason>``, exit
    status 2. Options are spelled out (no abbreviations: ``--t 2`` is not silently ``--time 2``), and a value
    like ``-1e3``, ``-inf`` or ``-nan`` is a value, not an option (argparse's own test knows ``-12`` and ``-1.5``
    only), so that its type refuses it by name."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(
            r"^-(\d[\d_]*\.?[\d_]*|\.\d[\d_]*)(e[-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)

    def error(self, message: str):
        self.exit(2, f"flexarm: error: {_one_line(message)}\n")


def _shown(text) -> str:
    """A command-line value as typed, quoted when it is empty or not printable (the error stays one line)."""
    text = str(text)
    return text if text.strip() and text.isprintable() else repr(text)


_QUOTED = r"""('.*'|".*")"""     # a value in argparse's message: its repr


def _one_line(message: str) -> str:
    """argparse's error message as ``<option> = <value>: <reason>``."""
    m = re.fullmatch(r"argument (\S+): (.*)", message, re.DOTALL)
    if m:
        option, rest = m.groups()
        if rest.startswith("= "):                       # from _value: value and reason already in place
            return f"{option} {rest}"
        if c := re.fullmatch(rf"invalid choice: {_QUOTED} \(choose from (.*)\)", rest, re.DOTALL):
            return f"{option} = {_shown(ast.literal_eval(c[1]))}: must be one of {c[2].replace(chr(39), '')}"
        if c := re.fullmatch(rf"invalid (int|float) value: {_QUOTED}", rest, re.DOTALL):
            kind = "an integer" if c[1] == "int" else "a number"
            return f"{option} = {_shown(ast.literal_eval(c[2]))}: must be {kind}"
        if c := re.fullmatch(rf"ignored explicit argument {_QUOTED}", rest, re.DOTALL):
            return f"{option} = {_shown(ast.literal_eval(c[1]))}: takes no value"
        if rest.startswith("expected "):                # "expected one argument"
            return f"{option} = (missing): expects a value"
        return f"{option} = (invalid): {_shown(rest)}"
    if m := re.fullmatch(r"the following arguments are required: (.*)", message, re.DOTALL):
        return f"{m[1]} = (missing): is required"
    if m := re.fullmatch(r"unrecognized arguments: (.*)", message, re.DOTALL):
        first, _, rest = m[1].partition(" ")
        if first.startswith("-"):
            option, eq, value = first.partition("=")
            return f"{_shown(option)} = {_shown(value if eq else rest) if (eq or rest) else '(none)'}: unknown option"
        return f"arguments = {_shown(m[1])}: unexpected (see --help)"
    return f"arguments = (invalid): {_shown(message)}"


def _value(kind: type, ok, reason: str):
    """An argparse type: the text as ``kind`` (int, or float: finite only), refused with ``reason`` unless
    ``ok(value)``; the error carries the value as typed."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not math.isfinite(value):
            what = "an integer" if kind is int else "a finite number"
            raise argparse.ArgumentTypeError(f"= {_shown(text)}: must be {what}")
        if not ok(value):
            raise argparse.ArgumentTypeError(f"= {_shown(text)}: {reason}")
        return value
    return parse


DEFAULT_TIME = 4.0       # slew time T [s] of slew and design without --time
MAX_SAMPLES = 10**6      # output samples: the 1 ms grid of a simulation (or verification over 2 T), input.csv
MAX_WORKERS = 256        # local processes or LocalCluster workers; more only oversubscribe a machine
MIN_INTERVALS = 20       # K >= the largest state count (19: 8 modes, hub, current) + 1, else the rest-to-rest NLP
                         # has more equations than unknowns (K = 1, 2 on a 1-mode scene: "infeasible" answers)
ANGLE_DEG = _value(float, lambda v: 1e-3 <= abs(v) <= 3600.0, "must satisfy 1e-3 <= |angle| <= 3600 deg (a "
                   "rest-to-rest slew, either sign, of at most ten turns)")
TIME = _value(float, lambda v: 1e-3 <= v <= 500.0, "must lie in [0.001, 500] s (the verification simulates 2 T on "
              "a 1 ms grid: at most 1e6 samples)")
T_END = _value(float, lambda v: 1e-3 <= v <= 1000.0, "must lie in [0.001, 1000] s (the output grid is 1 ms: at "
               "most 1e6 samples)")
POSITIVE_TIME = _value(float, lambda v: v > 0, "must be > 0 s")
LIMIT = _value(float, lambda v: 1e-12 <= v <= 1e15, "must be a positive limit in [1e-12, 1e15]")
ACCEL_FRACTION = _value(float, lambda v: 0 < v <= 0.5, "must satisfy 0 < accel_fraction <= 0.5")
RTOL = _value(float, lambda v: 1e-15 <= v < 1, "must lie in [1e-15, 1) (double precision cannot do better)")
ATOL = _value(float, lambda v: 1e-20 <= v < 1, "must lie in [1e-20, 1) (CVODES fails at 1e-300: the error weights "
              "overflow)")
INTERVALS = _value(int, lambda v: MIN_INTERVALS <= v <= 4000, f"must be an integer in {MIN_INTERVALS}..4000 (fewer "
                   "intervals over-determine the rest-to-rest NLP; 4000 is 10 x the refinement's cap)")
DEGREE = _value(int, lambda v: 1 <= v <= 5, "must be an integer in 1..5")
CURVE_POINTS = _value(int, lambda v: v == 0 or 3 <= v <= 401, "must be 0 (no curve) or an integer in 3..401")
DASK_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx)://)?"                      # [scheme://]HOST[:PORT]
                          r"(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)(?::(\d{1,5}))?")


def _refuse(option: str, value, reason: str):
    raise InputError(f"{option} = {_shown(value)}: {reason}")


def _add_tolerances(parser) -> None:
    parser.add_argument("--rtol", type=RTOL, default=1e-8, help="integrator relative tolerance (default 1e-8)")
    parser.add_argument("--atol", type=ATOL, default=1e-10, help="integrator absolute tolerance (default 1e-10)")


def _check_path(option: str, text: str, folder: bool) -> None:
    """An output folder that can be made or written (``folder``), or an existing readable file."""
    if "\0" in text:                             # no OS path holds one (pathlib would only answer False)
        _refuse(option, text, "contains a NUL character")
    try:
        path = Path(text)
        if not folder:
            if not (text.strip() and path.is_file() and os.access(path, os.R_OK)):
                _refuse(option, text, "is not a readable file")
            return
        if not text.strip():
            _refuse(option, text, "must name a folder")
        for p in (path, *path.parents):
            if p.exists():
                if not p.is_dir():
                    _refuse(option, text, f"{p} is a file, not a folder")
                if not os.access(p, os.W_OK | os.X_OK):
                    _refuse(option, text, f"cannot write in {p}")
                return
    except InputError:
        raise
    except (OSError, ValueError) as exc:        # a name too long, ...
        _refuse(option, text, f"is not a usable path ({getattr(exc, 'strerror', None) or exc})")


def _check_limits(args, scene) -> None:
    """--vmax bounds the drive's input (V, or N m for a torque drive); --imax needs a motor circuit."""
    kind = scene.drive.kind
    if args.imax is not None and kind != "voltage":
        _refuse("--imax", f"{args.imax:g}", f"has no meaning for {'an' if kind == 'angle' else 'a'} {kind} drive "
                f"(scene {scene.name}: no motor circuit in its model"
                + ("; --vmax bounds the hub torque [N m])" if kind == "torque" else ")"))
    if args.vmax is not None and kind == "angle":
        _refuse("--vmax", f"{args.vmax:g}", f"has no meaning for an angle drive (scene {scene.name}: the hub angle "
                "is prescribed)")


def _default_time(args) -> None:
    """--time defaults to 4 s (a minimum-time slew chooses its own: a given --time is refused there)."""
    if getattr(args, "minimum_time", False):
        if args.time is not None:
            _refuse("--time", f"{args.time:g}", "--minimum-time finds the slew time itself: give one or the other")
    elif args.time is None:
        args.time = DEFAULT_TIME


def _check_slew(args) -> None:
    """The scene-dependent checks of ``flexarm slew``; ``args.robust`` becomes {field: (lo, hi)} (or None)."""
    _default_time(args)
    scene = load_scene(args.scene)
    if scene.drive.kind == "angle":
        _refuse("scene", args.scene, "has an angle drive: optimal slews need a voltage or torque drive")
    _check_limits(args, scene)
    _check_path("--out", args.out, folder=True)
    if args.robust is not None:
        args.robust = parse_robust(args.robust, scene)


def _check_design(args) -> None:
    _default_time(args)
    scene = load_scene(args.scene)
    _check_limits(args, scene)
    _check_path("--out", args.out, folder=True)
    if args.accel_fraction is not None and args.profile != "trapezoidal":
        _refuse("--accel-fraction", f"{args.accel_fraction:g}", f"only the trapezoidal profile has one (--profile "
                f"is {args.profile})")
    if not args.time / MAX_SAMPLES <= args.dt <= args.time:
        _refuse("--dt", f"{args.dt:g}", f"must lie in [T/1e6, T] = [{args.time / MAX_SAMPLES:g}, {args.time:g}] s "
                "(at most 1e6 samples in input.csv)")
    kw = {} if args.accel_fraction is None else {"accel_fraction": args.accel_fraction}
    try:
        _check_designable(scene, make_profile(args.profile, math.radians(args.angle_deg), args.time, **kw))
    except InputError as exc:
        _refuse("--profile", args.profile, str(exc).removeprefix(f"profile {args.profile}: "))


def _check_simulate(args) -> None:
    scene = load_scene(args.scene)
    _check_path("--out", args.out, folder=True)
    if args.input is None:
        if args.hold != "linear":
            _refuse("--hold", args.hold, "applies to an --input signal (the built-in manoeuvre is sampled for a "
                    "linear hold)")
        return
    _check_path("--input", args.input, folder=False)
    try:
        DriveSignal.from_csv(args.input, scene.drive.kind, hold=args.hold)
    except InputError as exc:
        _refuse("--input", args.input, str(exc).removeprefix(f"input file {args.input}: "))


def _check_study(args) -> None:
    _check_path("study", args.study, folder=False)
    _check_path("--out", args.out, folder=True)
    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        _refuse("--workers", args.workers, f"must be an integer in 1..{MAX_WORKERS}")
    if args.max_cases is not None and args.max_cases < 1:
        _refuse("--max-cases", args.max_cases, "must be an integer >= 1")
    if args.dask is None:
        return
    if args.workers is not None:
        _refuse("--workers", args.workers, "excludes --dask (a Dask cluster sizes itself)")
    if args.dask.startswith("local:"):
        n = args.dask.removeprefix("local:")
        if not (n.isdecimal() and 1 <= int(n) <= MAX_WORKERS):
            _refuse("--dask", args.dask, f"local:N needs a worker count N in 1..{MAX_WORKERS}")
    elif not ((m := DASK_ADDRESS.fullmatch(args.dask)) and (m[1] is None or 1 <= int(m[1]) <= 65535)):
        _refuse("--dask", args.dask, "must be a scheduler address [tcp://]HOST[:PORT] (tls, ws, wss, ucx too) or "
                "local:N")


CHECKS = {"slew": _check_slew, "design": _check_design, "simulate": _check_simulate, "study": _check_study}


def _add_slew_request(parser) -> None:
    """The arguments every slew command shares: scene, angle, time and the drive limits."""
    parser.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="preset name or scene file")
    parser.add_argument("--angle-deg", type=ANGLE_DEG, default=45.0,
                        help="slew angle theta_T [deg], either sign, 1e-3 <= |theta_T| <= 3600 (default 45)")
    parser.add_argument("--time", type=TIME, default=None, help="slew time T [s], 1e-3 .. 500 (default 4)")
    parser.add_argument("--vmax", type=LIMIT, help="input limit: voltage [V], or hub torque [N m] for a torque drive "
                                                   "(default: the scene's)")
    parser.add_argument("--imax", type=LIMIT, help="current limit [A], voltage drives only (default: the scene's)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="flexarm", description=__doc__.splitlines()[0])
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
                                                "resolved; refined if verification asks)")
    sl.add_argument("--quiet", action="store_true", help="do not print the stages on stderr as they go")
    sl.add_argument("--minimum-time", action="store_true",
                    help="the shortest slew within the limits with no residual vibration (free T; with --robust "
                         "the samples share the input and T); the baselines are compared at that time")
    sl.add_argument("--insensitivity-points", type=CURVE_POINTS, default=INSENSITIVITY_POINTS,
                    help="values of the uncertain field (the robust band's first field; else EI over the first "
                         f"frequency +-20 %%) on every design's insensitivity curve (default {INSENSITIVITY_POINTS}; "
                         "0: none)")
    sl.add_argument("--degree", type=DEGREE, default=None,
                    help="collocation degree 1..5 (default: the lowest of 3, 4, 5 that resolves the first two modes "
                         "with K <= 400)")
    sl.add_argument("--scheme", choices=("legendre", "radau"), default="legendre",
                    help="collocation points (default legendre)")
    sl.add_argument("--hold", choices=("linear", "zoh"), default="linear", help="input hold (default linear)")
    sl.add_argument("--solver", choices=("fatrop", "ipopt"), default="fatrop",
                    help="NLP solver (default fatrop; Ipopt takes over when fatrop fails or passes 300 s)")
    sl.add_argument("--compile", choices=("auto", "yes", "no"), default="auto",
                    help="compile the NLP's derivatives to C: yes (once per model structure, cached; then solves "
                         "are ~5x faster), no, or auto (when cached or quick to compile; default)")
    sl.add_argument("--out", default="flexarm-out/slew", help="output folder (default flexarm-out/slew)")
    sl.set_defaults(func=_cmd_slew)
    add_study_parser(sub)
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
