"""Where a slew solve's time goes before the solver iterates: setting up CasADi's fatrop and Ipopt interfaces
against the NLP's size, and the whole solve (set-up included) with each, side by side in one run.

    python scripts/bench_solver_setup.py [--repeat 3] [--json docs/solver_setup.json]

Part 1: set-up time (``nlpsol`` construction) of both solvers for the em-Ke0.2 2-mode, degree-3 NLP at K = 60..400
and for the default scene's NLP (3 modes, degree 5, K = 400), with the number of NLP variables; a fit of the
fatrop set-up time to c n^a. Part 2: ``optimal_slew`` with solver "fatrop" and "ipopt" (stage derivatives in the
virtual machine, as on a fresh machine; no verification) on em-Ke0.2 2 modes K = 100 and on the default scene,
medians of ``--repeat`` runs, each run on a fresh transcription. This is what ``ocp.collocation.resolved_solver``'s
FATROP_MAX_VARIABLES is set against.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from model.dynamics import build_model
from model.scene import load_scene
from ocp import transcription
from ocp.collocation import FATROP_OPTIONS, IPOPT_OPTIONS
from ocp.slew import optimal_slew
from ocp.transcription import Options, Transcription

SETUP_CASES = [("em-Ke0.2", 2, 3, K) for K in (60, 100, 150, 200, 300, 400)] + [("em-cantilever", 3, 5, 400)]
SOLVE_CASES = [("em-Ke0.2", 2, math.pi / 4, 2.2, 24.0, 10.0, 100, 3), ("em-cantilever", 3, math.pi / 4, 4.0, 24.0,
                                                                        10.0, 400, 5)]


def setup_times(scene_name: str, modes: int, degree: int, K: int) -> dict:
    model = build_model(load_scene(scene_name).with_model(modes=modes))
    tr = Transcription((model,), Options(K=K, degree=degree, scheme="legendre", compiled=False))
    out = {"scene": scene_name, "modes": modes, "degree": degree, "K": K, "variables": tr.n_var}
    for name, options in (("fatrop", FATROP_OPTIONS), ("ipopt", IPOPT_OPTIONS)):
        start = time.perf_counter()
        tr.solver(name, options)
        out[f"{name}_setup_s"] = time.perf_counter() - start
    return out


def solve_time(case, solver: str) -> dict:
    name, modes, theta_T, T, vmax, imax, K, degree = case
    transcription._TRANSCRIPTIONS.clear()          # a fresh transcription: the set-up is part of the solve
    start = time.perf_counter()
    res = optimal_slew(load_scene(name).with_model(modes=modes), theta_T, T, vmax, imax, K=K, degree=degree,
                       solver=solver, compiled=False, verify_result=False, refine=False, fatrop_time_cap=None)
    return {"wall_s": time.perf_counter() - start, "solve_s": res.total_solve_time_s, "iterations": res.iterations,
            "status": res.status, "objective": res.objective}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    setups = []
    print("set-up of the solver interfaces (nlpsol construction)")
    for case in SETUP_CASES:
        row = setup_times(*case)
        setups.append(row)
        print(f"  {row['scene']:14s} {row['modes']} modes degree {row['degree']} K {row['K']:4d}: "
              f"{row['variables']:6d} variables, fatrop {row['fatrop_setup_s']:7.3f} s, ipopt {row['ipopt_setup_s']:.4f} s")
    n = np.array([r["variables"] for r in setups], float)
    t = np.array([r["fatrop_setup_s"] for r in setups])
    a, logc = np.polyfit(np.log(n), np.log(t), 1)
    print(f"  fatrop set-up ~ {math.exp(logc):.3g} n^{a:.2f} s")
    solves = []
    print(f"whole solves (set-up included), medians of {args.repeat}")
    for case in SOLVE_CASES:
        row = {"case": list(case)}
        for solver in ("fatrop", "ipopt"):
            runs = [solve_time(case, solver) for _ in range(args.repeat)]
            row[solver] = {"solve_s_median": statistics.median(r["solve_s"] for r in runs),
                           "iterations": runs[0]["iterations"], "status": runs[0]["status"],
                           "objective": runs[0]["objective"]}
        ratio = row["fatrop"]["solve_s_median"] / row["ipopt"]["solve_s_median"]
        print(f"  {case[0]} {case[1]} modes K {case[6]} degree {case[7]}: fatrop {row['fatrop']['solve_s_median']:.2f} s "
              f"({row['fatrop']['iterations']} it), ipopt {row['ipopt']['solve_s_median']:.2f} s "
              f"({row['ipopt']['iterations']} it): fatrop / ipopt {ratio:.2f}; objectives "
              f"{row['fatrop']['objective']:.7g} / {row['ipopt']['objective']:.7g}")
        solves.append(row)
    if args.json:
        args.json.write_text(json.dumps({"setup": setups, "fatrop_setup_fit": {"c": math.exp(logc), "a": a},
                                         "solves": solves}, indent=1))


if __name__ == "__main__":
    main()
