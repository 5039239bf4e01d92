"""What a robust slew costs a user (issue 12: robust em-Ke0.2, 3 modes, EI +-10 %, <= 15 s on a fresh machine).

    python scripts/bench_robust_slew.py [--against DIR] [--runs 1] [--json docs/bench_robust_slew.json]

Each run is a fresh Python process calling ``optimal_slew(load_scene("em-Ke0.2"), pi / 4, 2.2, 24, 10,
robust={"arm.EI": 0.1})`` with its defaults (mesh, samples, solver, compiled="auto", verification on the scene and
the high-fidelity scene, the dense band check): first on an empty compiled-code cache ("first": what a fresh
machine pays, compiling included), then on the cache that run filled ("second"). ``--against DIR``: the same
with another source tree (e.g. ``git archive <commit> | tar -x -C DIR``), interleaved with this one's runs, so
that the ratio is measured side by side. Reported per run: wall time of the call, the solve's own time
(``solve_time_s``) and how much of it the solver spent evaluating each NLP Function (where the tree reports it),
iterations, solver, objective, the worst re-simulated residual over the band and the verdicts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, math, time
from model.scene import load_scene
from ocp.slew import optimal_slew
t = time.perf_counter()
r = optimal_slew(load_scene("em-Ke0.2"), math.pi / 4, 2.2, 24.0, 10.0, robust={"arm.EI": 0.1})
wall = time.perf_counter() - t
print(json.dumps({"wall_s": wall, "solve_s": r.solve_time_s, "iterations": r.iterations, "solver": r.solver,
                  "objective": r.objective, "K": r.K, "degree": r.degree,
                  "evaluation_s": getattr(r.collocation, "evaluation_s", None),
                  "band_worst_m": {k: c.worst for k, c in r.band_check.items()},
                  "verdicts": {k: v.ok for k, v in r.verdicts.items()}}))
"""


def run(tree: Path, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "FLEXARM_CACHE": str(cache)}
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=tree, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", type=Path, help="another source tree, run interleaved with this one")
    ap.add_argument("--runs", type=int, default=1, help="first/second pairs per tree")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    trees = {"this tree": HERE, **({f"against {args.against}": args.against.resolve()} if args.against else {})}
    rows = {name: {"first": [], "second": []} for name in trees}
    for _ in range(args.runs):
        for name, tree in trees.items():
            with tempfile.TemporaryDirectory() as cache:
                for which in ("first", "second"):
                    r = run(tree, Path(cache))
                    rows[name][which].append(r)
                    print(f"{name:40s} {which:6s} wall {r['wall_s']:7.1f} s  solve {r['solve_s']:6.1f} s  "
                          f"{r['iterations']} it {r['solver']}  band worst {r['band_worst_m']}", flush=True)
    medians = {name: {which: float(np.median([r["wall_s"] for r in runs])) for which, runs in by.items()}
               for name, by in rows.items()}
    if args.against:
        for which in ("first", "second"):
            print(f"{which} run: {medians[f'against {args.against}'][which] / medians['this tree'][which]:.2f}x "
                  "faster than the other tree (wall, medians)")
    if args.json:
        args.json.write_text(json.dumps({"runs": rows, "median_wall_s": medians}, indent=1) + "\n")


if __name__ == "__main__":
    main()
