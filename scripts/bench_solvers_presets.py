"""Both NLP solvers on every preset (issue: optimal slews, "both solvers converge on every preset").

    python scripts/bench_solvers_presets.py [--json docs/bench_solvers_presets.json] [--presets a,b]

Each preset's design manoeuvre (``bench_modal_convergence.MANOEUVRES``; pi/4 in 4 s otherwise) and the issue's
hard em-Ke0.2 case (pi/4 in 2.2 s at 24 V / 10 A) are solved by ``optimal_slew`` with its defaults (K from the
modes, Legendre degree 3, piecewise-linear voltage, the scene's limits) once with fatrop and once with Ipopt,
the stage derivatives in CasADi's virtual machine (``compiled=False``: nothing to compile, times compare),
no mesh refinement and no verification: this measures whether the NLP converges, not the slew's quality
(``bench_slew.py`` does that). A fatrop row that fell back to Ipopt counts as a fatrop failure; every solve runs
in a forked process stopped after ``--cap`` seconds of wall time (a stopped row did not converge in time).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from bench_modal_convergence import DEFAULT, MANOEUVRES
from model.errors import SolverFailed
from model.scene import load_scene, preset_names
from ocp.collocation import call_with_time_cap
from ocp.slew import optimal_slew

HARD_CASE = ("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0)


def cases(presets: list[str]) -> list[tuple]:
    out = [(name, *MANOEUVRES.get(name, DEFAULT), None, None) for name in presets]
    if HARD_CASE[0] in presets:
        out.append(HARD_CASE)
    return out


def solve_row(name: str, theta_T: float, T: float, vmax, imax, solver: str, cap: float) -> dict:
    """One solve in a forked child process, stopped after ``cap`` seconds of wall time."""
    row = {"scene": name, "angle_deg": math.degrees(theta_T), "T": T, "vmax": vmax, "imax": imax, "solver": solver}
    start = time.perf_counter()
    out = call_with_time_cap(lambda: _solve(load_scene(name), theta_T, T, vmax, imax, solver), cap)
    row.update(out or {"converged": False, "status": f"stopped at the {cap:g} s cap", "iterations": None})
    row["wall_s"] = time.perf_counter() - start
    return row


def _solve(scene, theta_T: float, T: float, vmax, imax, solver: str) -> dict:
    try:
        res = optimal_slew(scene, theta_T, T, vmax, imax, solver=solver, verify_result=False,
                           compiled=False, fatrop_time_cap=None)
    except SolverFailed as exc:
        return {"converged": False, "status": str(exc.status), "iterations": exc.iterations, "message": str(exc)}
    own = res.solver == solver
    return {"converged": own, "status": res.status if own else res.note, "iterations": res.iterations,
            "K": res.K, "solve_s": res.solve_time_s, "modes": scene.model.modes}


def _cell(row: dict) -> str:
    if row["converged"]:
        return f"{row['solve_s']:.3g} / {row['iterations']} ({row['status']})"
    return f"not converged: {row['status']}" + (f", {row['iterations']} it" if row["iterations"] else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--presets", default=",".join(preset_names()))
    ap.add_argument("--cap", type=float, default=300.0, help="wall-time cap of one solve [s]")
    args = ap.parse_args()
    rows = []
    for case in cases(args.presets.split(",")):
        for solver in ("fatrop", "ipopt"):
            rows.append(solve_row(*case, solver, args.cap))
            print(json.dumps(rows[-1], default=float), flush=True)
    print("\n| scene | slew | K | fatrop: s / iterations | Ipopt: s / iterations |\n|---|---|---|---|---|")
    for f, i in zip(rows[::2], rows[1::2]):
        limits = f" at {f['vmax']:g} V / {f['imax']:g} A" if f["vmax"] else ""
        print(f"| {f['scene']} | {f['angle_deg']:g} deg in {f['T']:g} s{limits} | {f.get('K', '-')} | "
              f"{_cell(f)} | {_cell(i)} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()
