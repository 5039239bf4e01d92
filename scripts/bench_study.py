"""Benchmark: rigid-design simulations through the study machinery, serial, 2 local processes, 2-worker Dask.

The default scene (em-cantilever) with 2 modes, a cycloidal 45 deg slew in 4 s simulated over 8 s (rtol 1e-6,
atol 1e-8, CVODES Adams with the compiled right-hand side), EI swept over ``--ei`` values and payload mass over
``--payloads`` values (payload changes the mode shapes, hence the model structure: each payload value is one
structure, compiled once and cached on disk). Every case is a full study case: rigid design, simulation,
residual metrics, first coupled frequency, one CSV row. The compile cache is warmed first (not timed).

    python scripts/bench_study.py [--cases 1000] [--payloads 4] [--output-dt 0.002] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from ocp.study import parse_study, run_study


def definition(n_cases: int, n_payloads: int, output_dt: float) -> dict:
    n_ei = max(1, n_cases // n_payloads)
    return {"base": "em-cantilever", "name": "bench", "set": {"model.modes": 2},
            "slew": {"angle_deg": 45.0, "time": 4.0, "t_end": 8.0},
            "sweep": {"kind": "grid", "params": {
                "payload.mass": [float(v) for v in np.linspace(0.0, 0.3, n_payloads)],
                "arm.EI": [float(v) for v in np.linspace(60.0, 90.0, n_ei)]}},
            "tasks": {"run": ["rigid"]},
            "simulate": {"rtol": 1e-6, "atol": 1e-8, "method": "adams", "compiled": True, "output_dt": output_dt}}


def timed(study, **kw) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="bench_study_"))
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        run = run_study(study, folder, progress=False, figures=False, **kw)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        assert run.failed == 0, f"{run.failed} cases failed"
        return {"executor": run.executor, "cases": run.computed, "wall_s": wall, "cases_per_s": run.computed / wall,
                "main_process_cpu_s_per_case": cpu / max(run.computed, 1)}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--payloads", type=int, default=4)
    ap.add_argument("--output-dt", type=float, default=2e-3)
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    study = parse_study(definition(args.cases, args.payloads, args.output_dt))
    warm = parse_study(definition(args.payloads, args.payloads, args.output_dt))
    timed(warm, workers=1)                       # compile every structure once (disk cache), not timed
    out = {"cases": len(study.cases()), "payload_values": args.payloads, "output_dt": args.output_dt,
           "scene": "em-cantilever, NL4, 2 modes, inductance; 45 deg in 4 s, 8 s horizon, rtol 1e-6, adams compiled"}
    out["load_average_before"] = os.getloadavg()
    out["serial"] = timed(study, workers=1)
    print(out["serial"], flush=True)
    out["processes_2"] = timed(study, workers=2)
    print(out["processes_2"], flush=True)
    out["speedup_2_vs_1"] = out["processes_2"]["cases_per_s"] / out["serial"]["cases_per_s"]
    if not args.no_dask:
        out["dask_local_2"] = timed(study, dask="local:2")
        print(out["dask_local_2"], flush=True)
        out["dask_time_over_processes"] = out["dask_local_2"]["wall_s"] / out["processes_2"]["wall_s"]
    out["load_average_after"] = os.getloadavg()
    print(json.dumps({k: v for k, v in out.items() if not isinstance(v, dict)}, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
