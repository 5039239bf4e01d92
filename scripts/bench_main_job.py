"""The README's main job as a new user meets it: ``flexarm slew`` on the default scene, first run with an empty
compiled-code cache, then a second run that finds the cache, each a process of its own; wall time of the job and
of each stage (from the progress lines the job prints on stderr).

    python scripts/bench_main_job.py [--runs 1] [--json docs/main_job_time.json] [-- EXTRA FLEXARM SLEW ARGS]

The cache is a fresh temporary folder (``FLEXARM_CACHE``), so the first run compiles whatever the job compiles and
the second run is what a user sees from then on. ``--runs N`` repeats the pair N times (medians reported).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAGE = re.compile(r"^flexarm: \[\s*([0-9.]+) s\] (.*)$")


def run_job(cache: str, extra: list[str]) -> dict:
    """One ``flexarm slew`` process: wall time [s], exit status and its stages [(elapsed s, text)]."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "ocp.cli", "slew", *extra, "--out", out],
                              capture_output=True, text=True, env={**os.environ, "FLEXARM_CACHE": cache})
        wall = time.perf_counter() - start
    stages = [(float(m.group(1)), m.group(2)) for m in map(STAGE.match, proc.stderr.splitlines()) if m]
    return {"wall_s": wall, "exit": proc.returncode, "stages": stages,
            "table": [line for line in proc.stdout.splitlines() if line.strip()]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1, help="pairs of (first, second) runs; medians reported")
    ap.add_argument("--json", type=Path, help="write the runs here")
    ap.add_argument("extra", nargs="*", help="arguments for flexarm slew (after --)")
    args = ap.parse_args()
    pairs = []
    for _ in range(args.runs):
        with tempfile.TemporaryDirectory() as cache:
            pairs.append({"first": run_job(cache, args.extra), "second": run_job(cache, args.extra)})
    for which in ("first", "second"):
        walls = [p[which]["wall_s"] for p in pairs]
        print(f"{which} run: median {statistics.median(walls):.1f} s over {len(walls)} "
              f"(min {min(walls):.1f}, max {max(walls):.1f}); exit {[p[which]['exit'] for p in pairs]}")
        last, prev = pairs[-1][which]["stages"], 0.0
        for t, text in last:
            print(f"    [{t:7.1f} s] (+{t - prev:5.1f}) {text[:100]}")
            prev = t
    print("\n".join(pairs[-1]["second"]["table"][-10:]))
    if args.json:
        args.json.write_text(json.dumps({"command": ["flexarm", "slew", *args.extra], "runs": pairs}, indent=1))


if __name__ == "__main__":
    main()
