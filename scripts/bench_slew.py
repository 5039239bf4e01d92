"""Benchmark of the optimal slews (issue: optimal slews): solve times, the hard cases, robustness, minimum time.

    python scripts/bench_slew.py [--json docs/bench_slew.json] [--skip cases,transcription,robust,mintime]

(The solve-time comparison fatrop / Ipopt / rockit on one built NLP is ``scripts/bench_slew_rockit.py``.)

1. Hard cases (the issue's targets): the optimal slew with its defaults (``ocp.slew.optimal_slew``), verified on
   the scene and on the high-fidelity scene, against the rigid cycloidal design and ZVD (``ocp.comparison``).
2. Transcription axis: em-Ke0.2 with 2 modes, Legendre/Radau x degree 3/5 x K 60/120/240 x fatrop/Ipopt:
   solve time, iterations, the verified residual as a fraction of the rigid design's.
3. Robust slew: em-Ke0.2, one input for EI within +-10 % (ocp.slew's samples), against ZVD and the nominal optimum
   at 41 evenly spaced EI of the band (between the samples too).
4. Minimum time: em-Ke0.2, pi/4 at 24 V / 10 A with zero residual vibration, verified.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from model.scene import load_scene
from ocp.comparison import compare_slews
from ocp.baselines import baselines
from ocp.slew import minimum_time_slew, optimal_slew, rigid_minimum_time
from ocp.slew_result import BAND_POINTS
from ocp.bands import verify_band
from ocp.verify import high_fidelity, verify

EM_CASE = ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0)
HARD_CASES = [("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0), ("jsv-3m", math.pi / 6, 2.0, None, None),
              ("lab-link", math.pi / 2, 0.6, 10.0, 1.0), ("em-cantilever", math.pi / 4, 4.0, 24.0, 10.0)]


def hard_cases() -> list[dict]:
    rows = []
    for name, theta_T, T, vmax, imax in HARD_CASES:
        scene = load_scene(name)
        t0 = time.perf_counter()
        res = optimal_slew(scene, theta_T, T, vmax, imax)
        wall = time.perf_counter() - t0
        cmp = compare_slews(scene, theta_T, T, vmax, imax, res)
        row = {"scene": name, "angle_deg": math.degrees(theta_T), "T": T, "vmax": vmax, "imax": imax,
               "K": res.K, "scheme": res.scheme, "solver": res.solver, "iterations": res.iterations,
               "solve_s": res.total_solve_time_s, "wall_s": wall, "within_limits": res.within_limits}
        for design in ("rigid", "zvd", "optimal"):
            for which in ("same", "high_fidelity"):
                row[f"{design}_{which}"] = cmp.residual(design, which)
        row["zvd_within_limits"] = cmp.designs["zvd"].within_limits
        row["optimal_fraction_same"] = row["optimal_same"] / row["rigid_same"]
        row["optimal_fraction_hifi"] = row["optimal_high_fidelity"] / row["rigid_high_fidelity"]
        rows.append(row)
        print(f"  {name}: optimal {100 * row['optimal_fraction_same']:.3g} % of rigid (hifi "
              f"{100 * row['optimal_fraction_hifi']:.3g} %), {wall:.1f} s", flush=True)
    return rows


def transcription_axis(Ks=(60, 120, 240), degrees=(3, 5)) -> list[dict]:
    """em-Ke0.2 with 2 modes: scheme x degree x K x solver, each solved once without refinement; the solve time
    (stage derivatives in the virtual machine for all, so that the times compare; compiled, see
    bench_slew_rockit.py), iterations and the re-simulated residual of the exported voltage (same scene) as a
    fraction of rigid."""
    name, theta_T, T, vmax, imax = EM_CASE
    scene = load_scene(name).with_model(modes=2)
    rigid = verify(scene, baselines(scene, theta_T, T, vmax, imax)["rigid"].signal, T, theta_T)
    rows = []
    for scheme in ("legendre", "radau"):
        for degree in degrees:
            for K in Ks:
                for solver in ("fatrop", "ipopt"):
                    row = {"scheme": scheme, "degree": degree, "K": K, "solver": solver}
                    try:
                        res = optimal_slew(scene, theta_T, T, vmax, imax, K=K, degree=degree, scheme=scheme,
                                           solver=solver, refine=False, verify_result=False,
                                           fatrop_time_cap=None, raise_infeasible=False, compiled=False)
                        v = verify(scene, res.signal, T, theta_T)
                        row.update(solve_s=res.solve_time_s, iterations=res.iterations, status=res.status,
                                   used=res.solver, fraction=v.metrics.residual_amplitude
                                   / rigid.metrics.residual_amplitude)
                    except Exception as exc:   # a failed solve is a result of this benchmark, not a crash
                        row["error"] = str(exc)
                    rows.append(row)
                    print("  " + json.dumps(row, default=float), flush=True)
    return rows


def robust_band(fraction: float = 0.1) -> dict:
    """The robust slew over EI x (1 -+ fraction) against the nominal optimum and ZVD, each re-simulated at 41
    evenly spaced EI of the band (``ocp.bands.verify_band``: between the optimisation samples too)."""
    name, theta_T, T, vmax, imax = EM_CASE
    scene = load_scene(name)
    t0 = time.perf_counter()
    robust = optimal_slew(scene, theta_T, T, vmax, imax, robust={"arm.EI": fraction}, verify_result=False)
    wall = time.perf_counter() - t0
    nominal = optimal_slew(scene, theta_T, T, vmax, imax, verify_result=False)
    zvd = baselines(scene, theta_T, T, vmax, imax)["zvd"]
    band = {"arm.EI": (scene.arm.EI * (1 - fraction), scene.arm.EI * (1 + fraction))}
    checks = {k: verify_band(scene, sig, T, theta_T, band, BAND_POINTS)
              for k, sig in (("robust", robust.signal), ("nominal", nominal.signal), ("zvd", zvd.signal))}
    factors = checks["robust"].values[:, 0] / scene.arm.EI
    rows = [{"EI_factor": float(f), **{k: float(c.residual[i]) for k, c in checks.items()}}
            for i, f in enumerate(factors)]
    zvd_limits = verify(scene, zvd.signal, T, theta_T).limit_verdict(vmax, imax)
    return {"scene": name, "fraction": fraction, "wall_s": wall, "iterations": robust.iterations,
            "status": robust.status, "zvd_within_limits": zvd_limits.within_limits, "points": len(rows),
            "band": rows, "worst": {k: c.worst for k, c in checks.items()},
            "robust_beats_zvd_everywhere": all(r["robust"] < r["zvd"] for r in rows)}


def minimum_time() -> dict:
    name, theta_T, _, vmax, imax = EM_CASE
    scene = load_scene(name)
    t0 = time.perf_counter()
    mt = minimum_time_slew(scene, theta_T, vmax, imax)
    wall = time.perf_counter() - t0
    v = verify(scene, mt.signal, mt.T, theta_T)
    hv = verify(high_fidelity(scene), mt.signal, mt.T, theta_T)
    T_rigid = rigid_minimum_time(scene, theta_T, vmax, imax)
    return {"scene": name, "T_min": mt.T, "T_rigid_min": T_rigid, "T_min_over_rigid_min": mt.T / T_rigid,
            "wall_s": wall, "iterations": mt.solution.iterations,
            "residual_same": v.metrics.residual_amplitude, "residual_hifi": hv.metrics.residual_amplitude,
            "angle_error": v.metrics.angle_error_T, "peak_voltage": v.peak_voltage, "peak_current": v.peak_current}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--skip", default="", help="comma-separated parts to skip: cases, transcription, robust, mintime")
    args = ap.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    out = {"date": time.strftime("%Y-%m-%d")}
    if "cases" not in skip:
        print("hard cases")
        out["cases"] = hard_cases()
    if "transcription" not in skip:
        print("transcription axis (em-Ke0.2, 2 modes)")
        out["transcription"] = transcription_axis()
    if "robust" not in skip:
        out["robust"] = robust_band()
        print("robust: " + json.dumps(out["robust"]))
    if "mintime" not in skip:
        out["minimum_time"] = minimum_time()
        print("minimum time: " + json.dumps(out["minimum_time"]))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
