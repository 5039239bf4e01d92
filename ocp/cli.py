"""The ``flexarm`` command line. It parses arguments, calls model/ and ocp/, and writes one output folder.

Every error a user can cause ends in one line ``flexarm: error: ...`` and exit status 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from model.analysis import describe
from model.errors import FlexarmError, InputError
from model.scene import DEFAULT_SCENE, load_scene, preset_names
from model.fidelity import resolve_fidelity
from model.simulate import DriveSignal, simulate, write_summary
from ocp.inverse import enforce_limits, rigid_design
from ocp.profiles import PROFILE_KINDS, make_profile
from ocp.report import design_figures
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
    traj = simulate(scene, signal, t_end, rtol=args.rtol, atol=args.atol, method=args.method)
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
    summary = {"scene": scene.name, "level": scene.model.level, "drive": scene.drive.kind,
               "profile": profile.kind, "angle_deg": args.angle_deg, "time": profile.T, "dt": args.dt,
               "vmax": vmax, "imax": imax, **design.to_dict(), **flex.metrics.to_dict(),
               "rigid_final_angle_error": None if rigid is None else rigid.metrics.final_angle_error,
               "success": all(v.success for v in runs.values()),
               "flexible": flex.to_dict(), "rigid": None if rigid is None else rigid.to_dict()}
    write_summary(out / "summary.json", summary)
    _print_design_table(summary, runs)
    print(f"wrote {out}/input.csv, trajectory.csv, summary.json and figures")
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


def _parse_robust(text: str | None) -> dict | None:
    """"arm.EI=0.2,payload.mass=0.2" -> {"arm.EI": 0.2, "payload.mass": 0.2}; "EI" is short for arm.EI."""
    if not text:
        return None
    out = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep:
            raise InputError(f"--robust {text!r}: expected NAME=FRACTION pairs separated by commas")
        name = {"EI": "arm.EI"}.get(name, name)
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(f"--robust {text!r}: {value!r} is not a number") from None
    return out


def _cmd_slew(args) -> int:
    from ocp.comparison import compare_slews
    from ocp.slew import optimal_slew
    scene = load_scene(args.scene)
    theta_T, T = np.radians(args.angle_deg), args.time
    vmax = scene.limits.vmax if args.vmax is None else args.vmax
    imax = scene.limits.imax if args.imax is None else args.imax
    scene, _ = _resolved(scene, theta_T, T)
    result = optimal_slew(scene, theta_T, T, vmax, imax, K=args.K, degree=args.degree, scheme=args.scheme,
                          solver=args.solver, robust=_parse_robust(args.robust), hold=args.hold,
                          compiled={"auto": "auto", "yes": True, "no": False}[args.compile])
    comparison = compare_slews(scene, theta_T, T, vmax, imax, result)
    out = comparison.write(args.out)
    print(comparison.table())
    if not comparison.optimal_beats_rigid:
        print("  WARNING: re-simulated, the optimal input leaves MORE residual vibration than the rigid design "
              "(the collocation mesh does not resolve the model's modes); do not use it", file=sys.stderr)
    print(f"wrote {out}/summary.json, <name>_input.csv, trajectories and figures")
    return 0


def _add_slew_request(parser) -> None:
    """The arguments every slew command shares: scene, angle, time and the drive limits."""
    parser.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="preset name or scene file")
    parser.add_argument("--angle-deg", type=float, default=45.0, help="slew angle theta_T [deg] (default 45)")
    parser.add_argument("--time", type=float, default=4.0, help="slew time T [s] (default 4)")
    parser.add_argument("--vmax", type=float, help="input limit [V] (N m for a torque drive; default: the scene's)")
    parser.add_argument("--imax", type=float, help="current limit [A] (default: the scene's)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flexarm", description=__doc__.splitlines()[0])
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
    sim.add_argument("--t-end", type=float, help="end time [s] (default: twice the input's last sample time)")
    sim.add_argument("--out", default="flexarm-out/simulate", help="output folder (default flexarm-out/simulate)")
    sim.add_argument("--hold", choices=("linear", "zoh"), default="linear", help="interpolation between samples")
    sim.add_argument("--method", choices=("cvodes", "adams", "idas"), default="cvodes")
    sim.add_argument("--rtol", type=float, default=1e-8)
    sim.add_argument("--atol", type=float, default=1e-10)
    sim.set_defaults(func=_cmd_simulate)
    des = sub.add_parser("design", help="rigid inverse-dynamics design of a slew, verified on the flexible and rigid "
                                        "models over [0, 2T]")
    _add_slew_request(des)
    des.add_argument("--profile", choices=PROFILE_KINDS, default="cycloidal")
    des.add_argument("--accel-fraction", type=float, help="acceleration fraction of the trapezoidal profile")
    des.add_argument("--dt", type=float, default=1e-3, help="sample step of input.csv [s] (default 1 ms)")
    des.add_argument("--out", required=True, help="output folder")
    des.add_argument("--rtol", type=float, default=1e-8)
    des.add_argument("--atol", type=float, default=1e-10)
    des.set_defaults(func=_cmd_design)
    sl = sub.add_parser("slew", help="optimal slew (direct collocation) against rigid, ZV, ZVD and EI designs, each "
                                     "verified on the scene and on a higher-fidelity one")
    _add_slew_request(sl)
    sl.add_argument("--robust", help="robust slew over parameter samples, e.g. EI=0.2,payload.mass=0.2 "
                                     "(relative; absolute where the nominal value is 0)")
    sl.add_argument("--K", type=int, help="collocation intervals (default: the first two modes resolved; refined "
                                          "if verification asks)")
    sl.add_argument("--degree", type=int, default=3, help="collocation degree 1..5 (default 3)")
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
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except FlexarmError as exc:
        print(f"flexarm: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
