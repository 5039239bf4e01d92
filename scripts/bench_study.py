"""Benchmark: rigid-design study cases per case and batched, serial, 2 local processes, a 2-worker Dask LocalCluster.

The default scene (em-cantilever) with 2 modes, a cycloidal 45 deg slew in 4 s simulated over 8 s (rtol 1e-6,
atol 1e-8, CVODES Adams with the compiled right-hand side), EI swept over ``--cases / --payloads`` values and
payload mass over ``--payloads`` values (payload changes the mode shapes, hence the model structure: each payload
value is one structure, compiled once and cached on disk). Every case is a full study case: rigid design,
simulation, residual metrics, first coupled frequency, one CSV row. The compile cache is warmed first (not timed).

Runs, all in one invocation so that their ratios share the machine's state:

* per case (``chunk_size = 1``: one integration a case, the study's path before ``model.batch``): serial and 2
  local processes, once each (``--no-per-case`` skips them);
* batched (the study's default: ``model.batch.BATCH_SIZE`` cases an integration): serial, 2 local processes and
  Dask ``local:2`` (``--no-dask`` skips it), ``--repeat`` times each; the medians are reported;
* ``--batch-sizes``: serial batched runs of the first structure with those batch sizes (``chunk_size``), once each,
  the measurement behind BATCH_SIZE.

    python scripts/bench_study.py [--cases 1000] [--payloads 4] [--repeat 3] [--batch-sizes 10,25,50,125]
                                  [--no-per-case] [--no-dask] [--max-load 1.5] [--json docs/studies/bench_study.json]

Each run records its wall time, cases/s, the CPU time a case of this process and its workers (robust to other
load on a shared machine: ``2 / cpu_s_per_case`` bounds what two idle cores give) and the load average before
it; ``--max-load`` waits for a quiet machine before each run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from model.batch import BATCH_SIZE
from ocp.study import parse_study
from ocp.study_run import run_study

TARGET = 50.0
"""Cases a second the issue asks for on this 2-core machine."""
DEFAULT_JSON = Path(__file__).resolve().parents[1] / "docs" / "studies" / "bench_study.json"


def definition(n_cases: int, n_payloads: int, output_dt: float) -> dict:
    n_ei = max(1, n_cases // n_payloads)
    return {"base": "em-cantilever", "name": "bench", "set": {"model.modes": 2},
            "slew": {"angle_deg": 45.0, "time": 4.0, "t_end": 8.0},
            "sweep": {"kind": "grid", "params": {
                "payload.mass": [float(v) for v in np.linspace(0.0, 0.3, n_payloads)],
                "arm.EI": [float(v) for v in np.linspace(60.0, 90.0, n_ei)]}},
            "tasks": {"run": ["rigid"]},
            "simulate": {"rtol": 1e-6, "atol": 1e-8, "method": "adams", "compiled": True, "output_dt": output_dt}}


def cpu_seconds() -> float:
    """CPU time [s] of this process and of its finished child processes (workers, Dask nannies and workers)."""
    own, children = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def wait_for_load(max_load: float | None, timeout: float = 900.0) -> float:
    """Wait (up to ``timeout`` s) until the 1-minute load average is at most ``max_load``; return it."""
    deadline = time.time() + timeout
    while max_load is not None and os.getloadavg()[0] > max_load and time.time() < deadline:
        time.sleep(10)
    return os.getloadavg()[0]


def timed(study, max_load: float | None = None, **kw) -> dict:
    """One run of the study into a fresh folder: wall time [s], cases/s, CPU [s] a case of this process and its
    workers, and the 1-minute load average before it (after waiting for ``max_load``)."""
    folder = Path(tempfile.mkdtemp(prefix="bench_study_"))
    try:
        load = wait_for_load(max_load)
        t0, c0 = time.perf_counter(), cpu_seconds()
        run = run_study(study, folder, progress=False, figures=False, **kw)
        wall, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        assert run.failed == 0, f"{run.failed} cases failed"
        return {"executor": run.executor, "cases": run.computed, "wall_s": wall, "cases_per_s": run.computed / wall,
                "cpu_s_per_case": cpu / max(run.computed, 1), "load_average_1min_before": load}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def repeated(study, repeat: int, **kw) -> dict:
    """``repeat`` runs: medians of their wall time [s] and CPU [s] a case, every run's cases/s."""
    runs = [timed(study, **kw) for _ in range(repeat)]
    wall = statistics.median(r["wall_s"] for r in runs)
    return {"executor": runs[0]["executor"], "cases": runs[0]["cases"], "wall_s": wall,
            "cases_per_s": runs[0]["cases"] / wall, "repeat": repeat,
            "cpu_s_per_case": statistics.median(r["cpu_s_per_case"] for r in runs),
            "cases_per_s_runs": [r["cases_per_s"] for r in runs],
            "load_average_1min_before_runs": [r["load_average_1min_before"] for r in runs]}


def report(out: dict) -> str:
    """The results as a Markdown table: cases/s, CPU ms a case (this process and its workers), ratios."""
    per, bat, ratios = out.get("per_case", {}), out["batched"], out["ratios"]
    entries = []
    if per:
        entries += [("per case", "serial", per["serial"], "1"),
                    ("per case", "2 local processes", per["processes_2"],
                     f"{ratios['per_case_speedup_2_vs_1']:.2f}x its serial")]
    entries += [("batched", "serial", bat["serial"],
                 f"{ratios['batched_over_per_case_serial']:.2f}x per-case serial" if per else "1"),
                ("batched", "2 local processes", bat["processes_2"],
                 f"{ratios['batched_speedup_2_vs_1']:.2f}x its serial")]
    if "dask_local_2" in bat:
        entries.append(("batched", "Dask LocalCluster, 2 workers", bat["dask_local_2"],
                        f"wall time {ratios['dask_time_over_processes']:.2f}x the local processes'"))
    lines = ["| path | executor | cases/s | CPU ms a case | load before | ratio |", "|---|---|---|---|---|---|"]
    lines += [f"| {path} | {executor} | {r['cases_per_s']:.1f} | {1e3 * r['cpu_s_per_case']:.1f} | "
              f"{_load(r):.1f} | {ratio} |" for path, executor, r, ratio in entries]
    sizes = ", ".join(f"B = {r['batch_size']}: {r['cases_per_s']:.1f} ({1e3 * r['cpu_s_per_case']:.1f} ms)"
                      for r in out.get("batch_sizes", []))
    return "\n".join(lines) + (f"\n\nserial batched cases/s (CPU ms a case) by batch size: {sizes}" if sizes else "")


def _load(run: dict) -> float:
    """The largest 1-minute load average before the run(s)."""
    return max(run.get("load_average_1min_before_runs", [run.get("load_average_1min_before", 0.0)]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--payloads", type=int, default=4)
    ap.add_argument("--output-dt", type=float, default=2e-3)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each batched executor (median reported)")
    ap.add_argument("--batch-sizes", default="10,25,50,125", help="comma-separated; empty to skip")
    ap.add_argument("--no-per-case", action="store_true")
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--max-load", type=float, default=None,
                    help="before each run, wait (up to 15 min) for the 1-minute load average to fall to this")
    ap.add_argument("--json", default=str(DEFAULT_JSON))
    args = ap.parse_args()
    study = parse_study(definition(args.cases, args.payloads, args.output_dt))
    timed(parse_study(definition(args.payloads, args.payloads, args.output_dt)), workers=1)   # compile, not timed
    out = {"cases": len(study.cases()), "payload_values": args.payloads, "output_dt": args.output_dt,
           "batch_size": BATCH_SIZE, "target_cases_per_s": TARGET, "cpu_count": os.cpu_count(),
           "scene": "em-cantilever, NL4, 2 modes, inductance; 45 deg in 4 s, 8 s horizon, rtol 1e-6, adams compiled",
           "load_average_before": os.getloadavg()}
    if not args.no_per_case:
        out["per_case"] = {"serial": timed(study, args.max_load, workers=1, chunk_size=1),
                           "processes_2": timed(study, args.max_load, workers=2, chunk_size=1)}
        print("per case:", json.dumps(out["per_case"]), flush=True)
    out["batched"] = {"serial": repeated(study, args.repeat, max_load=args.max_load, workers=1),
                      "processes_2": repeated(study, args.repeat, max_load=args.max_load, workers=2)}
    if not args.no_dask:
        out["batched"]["dask_local_2"] = repeated(study, args.repeat, max_load=args.max_load, dask="local:2")
    print("batched:", json.dumps(out["batched"]), flush=True)
    bat = out["batched"]
    ratios = {"batched_speedup_2_vs_1": bat["processes_2"]["cases_per_s"] / bat["serial"]["cases_per_s"]}
    if "per_case" in out:
        per = out["per_case"]
        ratios["per_case_speedup_2_vs_1"] = per["processes_2"]["cases_per_s"] / per["serial"]["cases_per_s"]
        ratios["batched_over_per_case_serial"] = bat["serial"]["cases_per_s"] / per["serial"]["cases_per_s"]
    if "dask_local_2" in bat:
        ratios["dask_time_over_processes"] = bat["dask_local_2"]["wall_s"] / bat["processes_2"]["wall_s"]
    out["ratios"] = ratios
    sizes = [int(b) for b in args.batch_sizes.split(",") if b.strip()]
    one = parse_study(definition(args.cases // args.payloads, 1, args.output_dt))
    out["batch_sizes"] = [{"batch_size": b, **timed(one, args.max_load, workers=1, chunk_size=b)} for b in sizes]
    out["best_cases_per_s"] = max(bat[k]["cases_per_s"] for k in bat)
    out["target_met"] = out["best_cases_per_s"] >= TARGET
    out["load_average_after"] = os.getloadavg()
    out["table"] = report(out)
    print(out["table"])
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
