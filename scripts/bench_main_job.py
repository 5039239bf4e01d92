"""The README's main job as a new user meets it: ``flexarm slew`` on the default scene, first run with an empty
compiled-code cache, then a second run that finds the cache, each a process of its own; wall time of the job and
of each stage (from the progress lines the job prints on stderr), and the CPU seconds of the job's processes and
compilers (steadier than the wall on a shared machine; the 1-minute load average before each run is recorded).

    python scripts/bench_main_job.py [--runs 1] [--against DIR] [--json docs/main_job_time.json] [-- EXTRA ARGS]

The cache is a fresh temporary folder (``FLEXARM_CACHE``), so the first run compiles whatever the job compiles and
the second run is what a user sees from then on. ``--runs N`` repeats the pair N times (medians reported).
``--against DIR``: the same pairs with the code of another source tree (e.g. ``git archive <commit> | tar -x -C
DIR``), interleaved with this tree's, for a ratio measured side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STAGE = re.compile(r"^flexarm: \[\s*([0-9.]+) s\] (.*)$")
AGAINST = ("import sys; sys.path.insert(0, {0!r}); "      # another tree first, past an editable install's finder
           "sys.meta_path[:] = [f for f in sys.meta_path if not type(f).__module__.startswith('__editable__')]; "
           "from ocp.cli import main; sys.exit(main(sys.argv[1:]))")


def run_job(cache: str, extra: list[str], source: Path | None = None) -> dict:
    """One ``flexarm slew`` process (of the tree ``source``, default this one): wall time [s], exit status and
    its stages [(elapsed s, text)]."""
    command = ([sys.executable, "-m", "ocp.cli"] if source is None
               else [sys.executable, "-c", AGAINST.format(str(source))])
    with tempfile.TemporaryDirectory() as out:
        load, before, start = os.getloadavg()[0], resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
        proc = subprocess.run([*command, "slew", *extra, "--out", out], capture_output=True, text=True,
                              env={**os.environ, "FLEXARM_CACHE": cache})
        wall, after = time.perf_counter() - start, resource.getrusage(resource.RUSAGE_CHILDREN)
    stages = [(float(m.group(1)), m.group(2)) for m in map(STAGE.match, proc.stderr.splitlines()) if m]
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "exit": proc.returncode, "stages": stages, "load_before": load,
            "table": [line for line in proc.stdout.splitlines() if line.strip()]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1, help="pairs of (first, second) runs; medians reported")
    ap.add_argument("--against", type=Path, help="another source tree, run interleaved with this one")
    ap.add_argument("--json", type=Path, help="write the runs here")
    ap.add_argument("extra", nargs="*", help="arguments for flexarm slew (after --)")
    args = ap.parse_args()
    trees = {"this tree": None, **({f"against {args.against}": args.against} if args.against else {})}
    pairs = {label: [] for label in trees}
    for _ in range(args.runs):
        for label, source in trees.items():
            with tempfile.TemporaryDirectory() as cache:
                pairs[label].append({"first": run_job(cache, args.extra, source),
                                     "second": run_job(cache, args.extra, source)})
    medians = {}
    for label, runs in pairs.items():
        for which in ("first", "second"):
            walls = [p[which]["wall_s"] for p in runs]
            medians[label, which] = statistics.median(walls)
            cpu = statistics.median(p[which]["cpu_s"] for p in runs)
            print(f"{label}, {which} run: median {medians[label, which]:.1f} s over {len(walls)} "
                  f"(min {min(walls):.1f}, max {max(walls):.1f}), CPU {cpu:.1f} s (the job's processes and "
                  f"compilers); exit {[p[which]['exit'] for p in runs]}")
            last, prev = runs[-1][which]["stages"], 0.0
            for t, text in last:
                print(f"    [{t:7.1f} s] (+{t - prev:5.1f}) {text[:100]}")
                prev = t
        print("\n".join(runs[-1]["second"]["table"][-10:]))
    if args.against:
        for which in ("first", "second"):
            print(f"{which} run: {medians[f'against {args.against}', which] / medians['this tree', which]:.2f}x "
                  "faster here")
    if args.json:
        args.json.write_text(json.dumps({"command": ["flexarm", "slew", *args.extra], "load_after": os.getloadavg(),
                                         "runs": {k: v for k, v in pairs.items()}}, indent=1))


if __name__ == "__main__":
    main()
