"""How the smoothness weights set a robust slew's worst residual: fixed-time robust slews (``optimal_slew``, no
refinement, point blocks compiled) at several slope weights (the kink weight a tenth of it), each checked over its
band on the scene (41 points) and on the high-fidelity scene (5 points). The figures behind
``ocp.slew.ROBUST_WEIGHTS``.

    python scripts/bench_robust_weights.py [--weights 1e-6,1e-8,1e-9,1e-10] [--cases mt-1.84,mt-2.0,wide,jsv]
                                           [--json docs/bench_robust_weights.json]

Cases: mt-T: em-Ke0.2, pi/4 in T s at 24 V / 10 A, EI +-10 %, K = 160 (the robust minimum time's neighbourhood);
wide: em-Ke0.2, pi/4 in 2.2 s, EI x 0.64..1.44, the robust default mesh; jsv: jsv-3m, pi/6 in 2 s, EI +-20 %,
the robust default mesh. Prints one line a run: worst residual [m] on each scene, iterations, solve seconds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

from model.scene import load_scene
from ocp.bands import verify_band
from ocp.slew import optimal_slew

CASES = {
    "mt-1.84": ("em-Ke0.2", math.pi / 4, 1.84, 24.0, 10.0, ("arm.EI", 0.9, 1.1), 160),
    "mt-2.0": ("em-Ke0.2", math.pi / 4, 2.0, 24.0, 10.0, ("arm.EI", 0.9, 1.1), 160),
    "wide": ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0, ("arm.EI", 0.64, 1.44), None),
    "jsv": ("jsv-3m", math.pi / 6, 2.0, None, None, ("arm.EI", 0.8, 1.2), None),
}


def run(case: str, smooth: float) -> dict:
    name, theta_T, T, vmax, imax, (field, lo, hi), K = CASES[case]
    scene = load_scene(name)
    nominal = getattr(scene.arm, field.partition(".")[2])
    band = {field: (lo * nominal, hi * nominal)}
    t = time.perf_counter()
    r = optimal_slew(scene, theta_T, T, vmax, imax, robust=band, K=K, verify_result=False, refine=False,
                     compiled=True, weights={"smooth": smooth, "kink": smooth / 10})
    solve_s = time.perf_counter() - t
    same = verify_band(scene, r.signal, T, theta_T, band, 41)
    hifi = verify_band(scene, r.signal, T, theta_T, band, 5, high_fidelity_check=True)
    return {"case": case, "smooth": smooth, "kink": smooth / 10, "K": r.K, "degree": r.degree,
            "status": r.status, "iterations": r.iterations, "solve_s": solve_s, "worst_same_m": same.worst,
            "worst_high_fidelity_m": hifi.worst, "load_before": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", default="1e-6,1e-8,1e-9,1e-10")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    for case in args.cases.split(","):
        for smooth in (float(w) for w in args.weights.split(",")):
            row = run(case, smooth)
            rows.append(row)
            print(f"{case:8} smooth {smooth:7.0e}: worst {row['worst_same_m'] * 1e6:8.1f} um (scene), "
                  f"{row['worst_high_fidelity_m'] * 1e6:8.1f} um (high fidelity); K = {row['K']}, "
                  f"{row['iterations']} iterations, {row['solve_s']:.1f} s, {row['status']}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
