"""Which integrator and absolute tolerance ``ocp.verify.verify`` should use: CVODES BDF at atol 1e-10 and 1e-12
against CVODES Adams at atol 1e-10 (all at rtol 1e-8, compiled as ``compiled="auto"`` says), side by side, on each
preset's rigid cycloid over [0, 2T], on the scene and on its high-fidelity scene (``ocp.verify.high_fidelity``: 3
more modes, exact shortening).

Each run's error is measured against a reference at rtol 1e-11, atol 1e-14 (Adams): the largest tip-deflection
difference over the output grid, and the residual amplitude's relative difference. Times: CPU seconds of the process
(steadier than the wall on a shared machine), medians of ``--repeat`` runs taken in turn after one warm-up run of
each (which builds or loads the compiled code).

    python scripts/bench_verify_method.py [--repeat 3] [--only em-cantilever ...] [--json docs/bench_verify_method.json]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from datetime import datetime, timezone
from pathlib import Path

import casadi
import numpy as np

from model.scene import load_scene
from ocp.inverse import rigid_design
from ocp.profiles import make_profile
from ocp.verify import high_fidelity, verify

ROOT = Path(__file__).resolve().parents[1]
CASES = {"em-Ke0.2": (math.pi / 4, 2.2), "em-cantilever": (math.pi / 4, 4.0), "lab-link": (math.pi / 2, 0.6),
         "jsv-3m": (math.pi / 6, 2.0)}
CONFIGS = {"cvodes": ("cvodes", 1e-10), "cvodes-atol-1e-12": ("cvodes", 1e-12), "adams": ("adams", 1e-10)}
"""name: (method, atol) of each way compared."""


def _timed(scene, signal, T, theta, config):
    method, atol = CONFIGS[config]
    cpu = time.process_time()
    v = verify(scene, signal, T, theta, method=method, rtol=1e-8, atol=atol)
    return time.process_time() - cpu, v


def run_case(name: str, repeat: int) -> dict:
    theta, T = CASES[name]
    scene = load_scene(name)
    signal = rigid_design(scene, make_profile("cycloidal", theta, T)).signal
    out = {}
    for which, sc in (("scene", scene), ("high_fidelity", high_fidelity(scene))):
        ref = verify(sc, signal, T, theta, method="adams", rtol=1e-11, atol=1e-14)
        for m in CONFIGS:
            _timed(sc, signal, T, theta, m)         # warm-up: builds the integrator, loads or compiles the code
        runs = {m: [] for m in CONFIGS}
        for _ in range(repeat):
            for m in CONFIGS:
                runs[m].append(_timed(sc, signal, T, theta, m))
        row = {"modes": sc.model.modes, "shortening": sc.model.shortening,
               "reference_residual_m": ref.metrics.residual_amplitude}
        for m in CONFIGS:
            v = runs[m][-1][1]
            row[m] = {"cpu_s": float(np.median([r[0] for r in runs[m]])), "cpu_s_runs": [r[0] for r in runs[m]],
                      "nsteps": int(v.trajectory.stats["nsteps"]),
                      "max_tip_error_m": float(np.max(np.abs(v.trajectory["tip_deflection"]
                                                             - ref.trajectory["tip_deflection"]))),
                      "residual_rel_error": abs(v.metrics.residual_amplitude / ref.metrics.residual_amplitude - 1)}
        row["cpu_ratio_cvodes_over_adams"] = row["cvodes"]["cpu_s"] / row["adams"]["cpu_s"]
        out[which] = row
        print(f"{name} {which} ({sc.model.modes} modes, {sc.model.shortening}): " + "; ".join(
            f"{m} {row[m]['cpu_s']:.2f} s CPU, {row[m]['nsteps']} steps, tip error {row[m]['max_tip_error_m']:.1e} m, "
            f"residual {row[m]['residual_rel_error']:.1e} rel" for m in CONFIGS)
            + f"; BDF / Adams {row['cpu_ratio_cvodes_over_adams']:.2f}x", flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", nargs="*", default=None, choices=sorted(CASES))
    ap.add_argument("--json", default=str(ROOT / "docs" / "bench_verify_method.json"))
    args = ap.parse_args()
    path = Path(args.json)
    out = json.loads(path.read_text()) if path.exists() else {"cases": {}}
    out.update({"casadi": casadi.__version__, "python": platform.python_version(), "repeat": args.repeat,
                "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M"),
                "tolerances": "rtol 1e-8, atol as named; reference Adams rtol 1e-11, atol 1e-14"})
    for name in args.only or CASES:
        out["cases"][name] = run_case(name, args.repeat)
        path.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
