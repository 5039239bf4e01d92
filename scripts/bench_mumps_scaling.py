"""MUMPS's permuting scaling in Ipopt, on and off, on every preset's slew (issue 12: where a robust solve goes).

    python scripts/bench_mumps_scaling.py [--json docs/bench_mumps_scaling.json] [--presets a,b]

Each preset's design manoeuvre (``bench_modal_convergence.MANOEUVRES``; pi/4 in 4 s otherwise), the hard em-Ke0.2
case (pi/4 in 2.2 s at 24 V / 10 A) and its robust version (EI +-10 %) are solved by ``optimal_slew`` with
Ipopt, ``mumps_permuting_scaling`` 7 (MUMPS's automatic choice, Ipopt's default) and 0 (none) side by side in one
run, no refinement and no verification; reported: iterations, wall time of the call (NLP build included) and the
objective. MUMPS's analysis with the permuting scaling (a maximum-weight matching) took 5.5 s of an 11-sample
robust slew's 7 s of Ipopt initialisation and changes neither the iterations nor the optimum.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from bench_modal_convergence import DEFAULT, MANOEUVRES
from model.errors import FlexarmError
from model.scene import load_scene, preset_names
from ocp.slew import optimal_slew

HARD = ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0)


def solve(name, theta_T, T, vmax, imax, robust, scaling) -> dict:
    t = time.perf_counter()
    try:
        r = optimal_slew(load_scene(name), theta_T, T, vmax, imax, solver="ipopt", robust=robust,
                         solver_options={"mumps_permuting_scaling": scaling}, verify_result=False, refine=False)
    except FlexarmError as exc:
        return {"scaling": scaling, "error": str(exc)}
    return {"scaling": scaling, "iterations": r.iterations, "wall_s": time.perf_counter() - t,
            "objective": r.objective}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--presets", help="comma-separated preset names (default: all)")
    args = ap.parse_args()
    names = args.presets.split(",") if args.presets else list(preset_names())
    cases = [(n, *MANOEUVRES.get(n, DEFAULT), None, None, None) for n in names]
    if HARD[0] in names:
        cases += [(*HARD, None), (*HARD, {"arm.EI": 0.1})]
    rows = []
    for name, theta_T, T, vmax, imax, robust in cases:
        runs = [solve(name, theta_T, T, vmax, imax, robust, s) for s in (7, 0)]
        rows.append({"scene": name, "T": T, "robust": robust, "runs": runs})
        print(name, T, robust or "", " | ".join(
            f"scaling {r['scaling']}: " + (r["error"] if "error" in r else
                                           f"{r['iterations']} it {r['wall_s']:.2f} s f {r['objective']:.10g}")
            for r in runs), flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
