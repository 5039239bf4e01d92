"""Benchmark: a study of 100 optimal slews (issue 5: 2 modes, K = 100): total time and per-case medians.

em-Ke0.2 (the flexible-root hard scene) with 2 modes, 45 deg in 2.2 s at 24 V / 10 A, EI and the armature
resistance R_a each swept over 10 values in +-10 % (both are parameters of the built model, so all 100 cases
share one transcription: the NLP is built, and its stage derivatives compiled, once; the compile cache is warmed
before the timed run). Each case is a full study case: ``optimal_slew`` (fatrop, Legendre degree 3, K = 100, no
refinement) and the study's own verification of the exported signal on the case's scene (CVODES), one CSV row.

    python scripts/bench_study_optimal.py [--workers 1,2] [--json docs/studies/bench_study_optimal.json]

Reported per executor: wall time, cases/s, and the medians over cases of the solve time and of the case's wall
time (solve + NLP set-up + verification), from results.csv.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shutil
import statistics
import tempfile
import time
from datetime import date
from pathlib import Path

import numpy as np

from model.scene import load_scene
from ocp.study import parse_study
from ocp.study_run import run_study

DEFAULT_JSON = Path(__file__).resolve().parents[1] / "docs" / "studies" / "bench_study_optimal.json"


def definition(n_side: int = 10) -> dict:
    """The study: n_side x n_side cases of EI and R_a in +-10 % of em-Ke0.2's nominal values."""
    base = load_scene("em-Ke0.2")
    factors = np.linspace(0.9, 1.1, n_side) if n_side > 1 else np.ones(1)
    return {"base": "em-Ke0.2", "name": "bench_optimal", "set": {"model.modes": 2},
            "slew": {"angle_deg": 45.0, "time": 2.2, "vmax": 24.0, "imax": 10.0},
            "sweep": {"kind": "grid", "params": {"arm.EI": [float(f * base.arm.EI) for f in factors],
                                                 "motor.R_a": [float(f * base.motor.R_a) for f in factors]}},
            "tasks": {"run": ["optimal"]},
            "optimal": {"K": 100, "max_K": 100, "verify_result": False, "compiled": True}}


def timed(study, workers: int) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="bench_optimal_"))
    try:
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        run = run_study(study, folder, workers=workers, progress=False, figures=False)
        wall = time.perf_counter() - t0
        with open(folder / "results.csv") as fh:
            rows = list(csv.DictReader(fh))
        ok = [r for r in rows if r["status"] == "ok"]
        solve = [float(r["optimal.solve_time_s"]) for r in ok]
        case = [float(r["wall_time_s"]) for r in ok]
        iters = [int(float(r["optimal.iterations"])) for r in ok]
        return {"workers": workers, "executor": run.executor, "cases": run.computed, "failed": run.failed,
                "wall_s": wall, "cases_per_s": run.computed / wall, "median_solve_s": statistics.median(solve),
                "max_solve_s": max(solve), "median_case_s": statistics.median(case),
                "median_iterations": statistics.median(iters), "load_average_1min_before": load}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--json", default=str(DEFAULT_JSON))
    args = ap.parse_args()
    study = parse_study(definition())
    warm = parse_study(definition(1))          # one case: builds and compiles the NLP (not timed)
    t0 = time.perf_counter()
    timed(warm, 1)
    warm_s = time.perf_counter() - t0
    runs = [timed(study, int(w)) for w in args.workers.split(",")]
    out = {"date": date.today().isoformat(), "machine": platform.platform(), "cpu_count": os.cpu_count(),
           "warm_up_s": warm_s, "runs": runs}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    print("| workers | cases | failed | wall s | cases/s | median solve s | max solve s | median case s | "
          "median iterations | load before |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        print(f"| {r['workers']} | {r['cases']} | {r['failed']} | {r['wall_s']:.1f} | {r['cases_per_s']:.2f} | "
              f"{r['median_solve_s']:.3f} | {r['max_solve_s']:.3f} | {r['median_case_s']:.2f} | "
              f"{r['median_iterations']:g} | {r['load_average_1min_before']:.1f} |")
    print(f"warm-up (build + compile, one case): {warm_s:.1f} s")


if __name__ == "__main__":
    main()
