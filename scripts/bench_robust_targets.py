"""Issue 13's robust-slew targets, each run as a user would call it and judged against its yardstick.

    python scripts/bench_robust_targets.py [--cases wide,three,mintime,jsv] [--json-dir docs/bench_robust_targets]

Yardstick of a case: the rigid cycloidal design's residual on the NOMINAL scene (``SlewResult.rigid_residual``
"same"), a fixed number per case. Cases (``optimal_slew`` / ``verified_minimum_time`` with their defaults: mesh,
samples, solver, compiled="auto", verification and the dense band check on the scene and on the high-fidelity
scene):

* wide: em-Ke0.2, pi/4 in 2.2 s at 24 V / 10 A, robust over EI x 0.64..1.44 (the first frequency +-20 %);
  target: <= 5 % of the yardstick at every checked point, on both scenes, within the limits. wide-K180: the
  same on K = 180 intervals (``MESH``). wider-3s: pi/4 in 3 s over EI x 0.5..2 (the first frequency x
  0.71..1.41, a width of 0.70 in the shapers' terms, two-hump EI's is 0.725), its own yardstick. widest-2.2s,
  widest-3s: EI x 0.49..2.1 (the first frequency x 0.70..1.45, a width of 0.75 > 0.725) in 2.2 s and in 3 s;
  width1-2.2s, width1-3s: EI x 0.36..2.56 (x 0.6..1.6, a width of 1.0 > three-hump EI's 0.964) in 2.2 s and 3 s.
* three: the same slew robust over EI +-20 %, payload.mass 0..0.1 kg, root.K_e +-30 %; target: <= 5 % of the
  yardstick on the 200-point random check (and the axes), wall <= 2 min. payload: over payload.mass 0..0.1 kg
  alone (a band that changes the inertia: the hub still moves at T on its heavier samples).
* mintime: robust minimum time, em-Ke0.2, pi/4, 24 V / 10 A, EI +-10 %, searched with residual_max 5 % of the
  2.2 s case's yardstick; targets: T shorter than the rigid bang-bang through the EI shaper, the high-fidelity
  band residual <= 5 % of that yardstick, within the limits, wall <= 5 min. Also measured (``shaped_bang_bang``,
  not in the wall time): the residual that bang-bang leaves over the band through the ZVD and EI shapers.
* jsv: jsv-3m, pi/6 in 2 s, EI +-20 %; target: the high-fidelity band residual <= 5 % of its yardstick.

Reported per case: wall time of the call [s], solve time, iterations, samples, the worst band residual per scene
[m] and as a fraction of the yardstick, the verdicts, and for mintime T and the bounds; a case whose solver fails
is a row with its error. ``--json-dir``: one JSON file a case (DIR/<case>.json), so cases can run separately.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from model.analysis import drive_modes
from model.dynamics import build_model
from model.errors import FlexarmError
from model.simulate import DriveSignal
from ocp.bands import verify_band
from ocp.baselines import shaper_tuning
from ocp.minimum_time import minimum_time_slew
from ocp.shaping import make_shaper, shape_signal
from model.scene import load_scene
from ocp.inverse import rigid_design
from ocp.profiles import make_profile
from ocp.slew import optimal_slew, verified_minimum_time
from ocp.verify import verify

CASES = {
    "wide": ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0, {"arm.EI": "0.64:1.44"}),
    "wide-K180": ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0, {"arm.EI": "0.64:1.44"}),
    "wider-3s": ("em-Ke0.2", math.pi / 4, 3.0, 24.0, 10.0, {"arm.EI": "0.5:2.0"}),
    "widest-2.2s": ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0, {"arm.EI": "0.49:2.1"}),
    "widest-3s": ("em-Ke0.2", math.pi / 4, 3.0, 24.0, 10.0, {"arm.EI": "0.49:2.1"}),
    "width1-2.2s": ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0, {"arm.EI": "0.36:2.56"}),
    "width1-3s": ("em-Ke0.2", math.pi / 4, 3.0, 24.0, 10.0, {"arm.EI": "0.36:2.56"}),
    "three": ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0,
              {"arm.EI": 0.2, "payload.mass": 0.1, "root.K_e": 0.3}),
    "payload": ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0, {"payload.mass": 0.1}),
    "mintime": ("em-Ke0.2", math.pi / 4, None, 24.0, 10.0, {"arm.EI": 0.1}),
    "jsv": ("jsv-3m", math.pi / 6, 2.0, None, None, {"arm.EI": 0.2}),
}
MESH = {"wide-K180": {"K": 180}}
"""Cases run on a finer mesh than the robust default (which resolves the first mode only): K = 180 resolves the
second mode too."""


def band(scene, spec: dict) -> dict:
    """The robust argument: "lo:hi" factors become absolute (lo, hi) values; a number stays relative."""
    out = {}
    for name, v in spec.items():
        if isinstance(v, str):
            lo, hi = (float(x) for x in v.split(":"))
            nominal = scene.value(name)
            out[name] = (lo * nominal, hi * nominal)
        else:
            out[name] = v
    return out


def rigid_residual(name: str, theta_T: float, T: float) -> float:
    """The rigid cycloidal design's residual [m] on the nominal scene (the yardstick)."""
    scene = load_scene(name)
    signal = rigid_design(scene, make_profile("cycloidal", theta_T, T)).signal
    return verify(scene, signal, T, theta_T).metrics.residual_amplitude


def shaped_bang_bang(scene, theta_T: float, vmax: float, imax: float, band: dict) -> dict:
    """What a shaper user would run: the rigid minimum-time slew (the bang-bang of ``rigid_minimum_time``) through
    the ZVD and EI shapers tuned to the drive-connected mode; per shaper its time [s], the worst residual [m] over
    the band (41 points on the scene, 5 on the high-fidelity scene) and the peak current at nominal [A]."""
    rigid = minimum_time_slew(scene.with_model(rigid=True), theta_T, vmax, imax, K=400, degree=3, scheme="radau",
                              solver="ipopt", electrical="keep", zero_vibration=False)
    f, zeta = shaper_tuning(scene)
    out = {}
    for name in ("zvd", "ei"):
        shaper = make_shaper(name, f, zeta)
        t, y = shape_signal(rigid.signal.t, rigid.signal.values[:, 0], shaper)
        signal = DriveSignal(t, y[:, None], names=rigid.signal.names)
        T = rigid.T + shaper.duration
        out[name] = {"T": T, "peak_current_a": verify(scene, signal, T, theta_T).peak_current,
                     "worst_same_m": verify_band(scene, signal, T, theta_T, band, 41).worst,
                     "worst_high_fidelity_m": verify_band(scene, signal, T, theta_T, band, 5,
                                                          high_fidelity_check=True).worst}
    return out


def run(case: str, yardstick_2p2: float | None) -> dict:
    name, theta_T, T, vmax, imax, spec = CASES[case]
    scene = load_scene(name)
    t = time.perf_counter()
    try:
        if T is None:
            r = verified_minimum_time(scene, theta_T, vmax, imax, robust=band(scene, spec),
                                      residual_max=0.05 * yardstick_2p2)
        else:
            r = optimal_slew(scene, theta_T, T, vmax, imax, robust=band(scene, spec), **MESH.get(case, {}))
    except FlexarmError as exc:
        return {"case": case, "scene": name, "robust": {k: str(v) for k, v in spec.items()},
                "wall_s": time.perf_counter() - t, "error": str(exc)}
    wall = time.perf_counter() - t
    yardstick = r.rigid_residual["same"] if T is not None else yardstick_2p2
    out = {"case": case, "scene": name, "T": r.T, "robust": {k: str(v) for k, v in spec.items()}, "wall_s": wall,
           "solve_s": r.total_solve_time_s, "iterations": r.iterations, "solver": r.solver, "K": r.K,
           "degree": r.degree, "yardstick_m": yardstick, "verified": r.verified,
           "verdicts": {k: v.reason or "ok" for k, v in r.verdicts.items()}, "within_limits": r.within_limits,
           "note": r.note}
    if len(r.robust) == 1:      # the band's width in the shapers' terms: |f1(hi) - f1(lo)| / f1(nominal)
        (field, (lo, hi)), = r.robust.items()
        f1 = {k: drive_modes(build_model(scene.replace(field, v) if v is not None else scene)).natural_frequency_hz[0]
              for k, v in (("lo", lo), ("hi", hi), ("nominal", None))}
        out["frequency_width"] = abs(f1["hi"] - f1["lo"]) / f1["nominal"]
    for which, check in r.band_check.items():
        out[f"band_{which}"] = {"points": int(check.residual.size), "worst_m": check.worst,
                                "worst_at": {k: float(v) for k, v in check.worst_values.items()},
                                "worst_over_yardstick": None if not yardstick else check.worst / yardstick}
    if r.minimum_time:
        out["minimum_time"] = r.minimum_time
        out["shaped_bang_bang"] = shaped_bang_bang(scene, theta_T, vmax, imax, r.robust)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--json-dir", type=Path, help="write DIR/<case>.json for every case run")
    args = ap.parse_args()
    yardstick = None
    for case in args.cases.split(","):
        if case == "mintime" and yardstick is None:      # the 2.2 s case's yardstick, without its robust solve
            yardstick = rigid_residual("em-Ke0.2", math.pi / 4, 2.2)
        row = run(case, yardstick)
        if case == "wide" and "error" not in row:
            yardstick = row["yardstick_m"]
        print(json.dumps(row), flush=True)
        if args.json_dir:
            args.json_dir.mkdir(parents=True, exist_ok=True)
            (args.json_dir / f"{case}.json").write_text(json.dumps(row, indent=1) + "\n")


if __name__ == "__main__":
    main()
