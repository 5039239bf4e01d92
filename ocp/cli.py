"""The ``flexarm`` command line. It parses arguments, calls model/ and ocp/, and writes one output folder.

Every error a user can cause ends in one line ``flexarm: error: ...`` and exit status 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from model.analysis import describe
from model.errors import FlexarmError
from model.scene import DEFAULT_SCENE, load_scene, preset_names
from model.simulate import DriveSignal, simulate, write_summary


def _cmd_presets(args) -> int:
    print("\n".join(preset_names()))
    return 0


def _cmd_show(args) -> int:
    info = describe(load_scene(args.scene))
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
    signal = DriveSignal.from_csv(args.input, scene.drive.kind, hold=args.hold)
    traj = simulate(scene, signal, args.t_end, rtol=args.rtol, atol=args.atol, method=args.method)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    traj.to_csv(out / "trajectory.csv")
    summary = {"scene": scene.name, "level": scene.model.level, "modes": scene.model.modes,
               "success": traj.success, "message": traj.message, "t_end": float(traj.t[-1]), **traj.stats}
    for name in ("theta", "tip_deflection", "current"):
        if name in traj.state_names + traj.output_names:
            summary[f"final_{name}"] = float(traj[name][-1])
            summary[f"peak_abs_{name}"] = float(np.max(np.abs(traj[name])))
    write_summary(out / "summary.json", summary)
    print(f"simulated {scene.name} to t = {traj.t[-1]:g} s: {traj.message}; wrote {out}/trajectory.csv, summary.json")
    return 0 if traj.success else 1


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
    sim.add_argument("--input", required=True, help="CSV with header: t and voltage | torque | theta,theta_dot,theta_ddot")
    sim.add_argument("--t-end", type=float, required=True, help="end time [s]")
    sim.add_argument("--out", required=True, help="output folder")
    sim.add_argument("--hold", choices=("linear", "zoh"), default="linear", help="interpolation between samples")
    sim.add_argument("--method", choices=("cvodes", "idas"), default="cvodes")
    sim.add_argument("--rtol", type=float, default=1e-8)
    sim.add_argument("--atol", type=float, default=1e-10)
    sim.set_defaults(func=_cmd_simulate)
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
