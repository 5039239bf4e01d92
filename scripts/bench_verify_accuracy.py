"""How accurately ``ocp.verify.verify`` measures a quiet design's residual: the default scene's optimal slew (45 deg in
4 s at 24 V / 10 A, ``optimal_slew`` defaults), verified on the scene and on its high-fidelity scene at verify's
tolerances (rtol 1e-8, atol 1e-10) and tighter ones, against a reference run with CVODES Adams at rtol 1e-11, atol
1e-14; CPU seconds of each run (after one warm-up run) and CVODES' steps.

    python scripts/bench_verify_accuracy.py [--json docs/bench_verify_accuracy.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from datetime import datetime, timezone
from pathlib import Path

from model.scene import load_scene
from ocp.slew import optimal_slew
from ocp.verify import high_fidelity, verify

ROOT = Path(__file__).resolve().parents[1]
TOLERANCES = ((1e-8, 1e-10), (1e-8, 1e-12), (1e-8, 1e-13), (1e-10, 1e-12))
"""(rtol, atol) of each run; the first is verify's default."""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(ROOT / "docs" / "bench_verify_accuracy.json"))
    args = ap.parse_args()
    scene, theta_T, T = load_scene("em-cantilever"), math.pi / 4, 4.0
    result = optimal_slew(scene, theta_T, T, 24.0, 10.0, verify_result=False)
    out = {"date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M"), "case": "em-cantilever optimal, "
           f"45 deg in 4 s, K = {result.K}, degree {result.degree}", "scenes": {}}
    for which, sc in (("scene", scene), ("high_fidelity", high_fidelity(scene))):
        ref = verify(sc, result.signal, T, theta_T, method="adams", rtol=1e-11, atol=1e-14).metrics.residual_amplitude
        verify(sc, result.signal, T, theta_T)                                   # warm-up: loads or compiles
        rows = []
        for rtol, atol in TOLERANCES:
            cpu = time.process_time()
            v = verify(sc, result.signal, T, theta_T, rtol=rtol, atol=atol)
            rows.append({"rtol": rtol, "atol": atol, "cpu_s": time.process_time() - cpu,
                         "nsteps": int(v.trajectory.stats["nsteps"]), "residual_m": v.metrics.residual_amplitude,
                         "relative_error": v.metrics.residual_amplitude / ref - 1})
        out["scenes"][which] = {"reference_residual_m": ref, "peak_tip_deflection_m":
                                v.metrics.peak_tip_deflection, "runs": rows}
        for r in rows:
            print(f"{which}: rtol {r['rtol']:g}, atol {r['atol']:g}: {r['residual_m']:.4e} m "
                  f"({r['relative_error']:+.1e} of {ref:.4e} m), {r['cpu_s']:.2f} s CPU, {r['nsteps']} steps",
                  flush=True)
    Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
