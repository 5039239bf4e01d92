"""Modal convergence on every preset: N = 1, 2, 3, 5 assumed modes against N = 8, under each preset's design input.

Each preset is driven by its rigid inverse-dynamics cycloidal design (JSV arms: pi/6 in 2 s; lab link: 90 deg in
0.6 s; electromechanical cases: pi/4 in 4 s) and simulated over [0, 2T] with NL4 at rtol 1e-9. Reported: the max
tip-deflection difference as a percentage of the N = 8 peak, the max hub-angle difference [rad], and the wall time
of each run. This is the convergence part of the accuracy check of the model issue (3 modes, quartic model).

    python scripts/bench_modal_convergence.py [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from model.scene import load_scene, preset_names
from model.simulate import simulate
from ocp.inverse import design_signal
from ocp.profiles import make_profile

MANOEUVRES = {"jsv-1m": (np.pi / 6, 2.0), "jsv-3m": (np.pi / 6, 2.0), "lab-link": (np.pi / 2, 0.6)}
DEFAULT = (np.pi / 4, 4.0)
MODES = (1, 2, 3, 5)
REFERENCE_MODES = 8


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    table = {}
    for name in preset_names():
        scene = load_scene(name)
        theta_T, T = MANOEUVRES.get(name, DEFAULT)
        signal = design_signal(scene, make_profile("cycloidal", theta_T, T))
        runs = {}
        for n in MODES + (REFERENCE_MODES,):
            start = time.perf_counter()
            traj = simulate(scene.with_model(modes=n), signal, 2 * T, rtol=1e-9, atol=1e-12)
            runs[n] = (traj["tip_deflection"], traj["theta"], time.perf_counter() - start)
        tip_ref, theta_ref, _ = runs[REFERENCE_MODES]
        peak = float(np.max(np.abs(tip_ref)))
        table[name] = {"peak_tip_m": peak, "modes": {
            n: {"tip_error_pct_of_peak": float(np.max(np.abs(runs[n][0] - tip_ref)) / peak * 100),
                "theta_error_rad": float(np.max(np.abs(runs[n][1] - theta_ref))), "wall_s": runs[n][2]}
            for n in MODES}}
        row = "  ".join(f"N={n}: {v['tip_error_pct_of_peak']:.3f}% {v['theta_error_rad']:.1e} rad"
                        for n, v in table[name]["modes"].items())
        print(f"{name:18s} peak {peak:.3e} m  {row}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(table, fh, indent=2)


if __name__ == "__main__":
    main()
