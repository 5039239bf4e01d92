"""Solve time of the optimal slew: flexarm (fatrop, Ipopt) beside the same problem in rockit (Ipopt, fatrop).

The case of the issue: em-Ke0.2 with 2 modes (inductance kept), pi/4 in 2.2 s, vmax 24 V, imax 10 A, K = 100,
collocation degree 3 on ``optimal_slew``'s default scheme. flexarm is ``ocp.slew.optimal_slew`` (no
verification, no refinement, no fatrop time cap) and its time is ``SlewResult.solve_time_s`` (the NLP solve);
rockit is ``scripts/_rockit_slew.py`` (the same OCP, scaling and initial guess) and its time is the wall time
of ``ocp.solve()``. flexarm runs twice: its stage derivatives compiled to C (``compiled=True``; on a cold
cache the compile is part of "build s") and in CasADi's virtual machine ("(VM)", ``compiled=False``). Each
solver is built once (not timed with the solves: "build s" is the transcription and the NLP solver's
construction (two flexarm rows of one evaluation share one cached transcription: the Ipopt row's build is its
solver only), "first s" the first, warm-up solve, which for rockit also creates the solver),
then solved ``--repeats`` times from the same initial guess; "solve s" is the median. A solver that fails is
reported with its error, not hidden. The optimum check compares every objective and the voltage at the knots
with flexarm-fatrop's.

rockit + fatrop (``--rockit-fatrop``, off by default: it adds about 90 s to fail) is rockit's DirectCollocation
with CasADi's fatrop plugin. In rockit 0.6.7 it fails at the plugin's structure detection: rockit puts the
path rows of knot k after the continuity row that brings in x_{k+1} ("Constraint found depending on a state of
the previous interval"), and even with those rows left out (tried once) the detector splits the K = 100
intervals into 301 (Radau) or 1694 (Legendre) stages, "specified structure of A does not correspond to what
the interface can handle". rockit's own fatrop method, ``external_method("fatrop")``, is
no alternative here: its default mode needs the ``fatropy`` package (not on the package index), its
"interface" mode builds the bundled fatrop with cmake and then segfaults in the solve of rockit's own
hello-world example, and it is multiple shooting with one RK4 step per interval, unstable on the electrical
pole at this mesh (h / (L_a/R_a) = 22 ms / 2.1 ms, beyond RK4's 2.8).

    nice python scripts/bench_slew_rockit.py [--json PATH] [--repeats 3] [--scheme legendre] [--rockit-fatrop]
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import platform
import statistics
import sys
import time
from datetime import date
from importlib.metadata import version
from pathlib import Path

import casadi
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _rockit_slew import rockit_slew  # noqa: E402
from model.dynamics import build_model  # noqa: E402
from model.scene import load_scene  # noqa: E402
from ocp.collocation import FATROP_OPTIONS, IPOPT_OPTIONS  # noqa: E402
from ocp.transcription import Options, transcribe  # noqa: E402
from ocp.slew import optimal_slew  # noqa: E402

ROCKIT = version("rockit-meco")   # rockit.__version__ is stale (0.2.2) in the 0.6.7 wheel
CASE = {"scene": "em-Ke0.2", "modes": 2, "theta_T": math.pi / 4, "T": 2.2, "vmax": 24.0, "imax": 10.0}


def _flexarm(scene, solver: str, K: int, degree: int, scheme: str, repeats: int, compiled: bool) -> dict:
    """Build flexarm's transcription and ``solver`` once, then time ``repeats`` solves of the case."""
    start = time.perf_counter()
    tr = transcribe(build_model(scene), Options(K=K, degree=degree, scheme=scheme, hold="linear",
                                                compiled=compiled))
    tr.solver(solver, {"ipopt": IPOPT_OPTIONS, "fatrop": FATROP_OPTIONS}[solver])   # what the solves will use
    build = time.perf_counter() - start
    runs = []
    for _ in range(repeats + 1):
        runs.append(optimal_slew(scene, CASE["theta_T"], CASE["T"], CASE["vmax"], CASE["imax"], K=K,
                                 degree=degree, scheme=scheme, solver=solver, verify_result=False, refine=False,
                                 raise_infeasible=False, fatrop_time_cap=None, compiled=compiled))
    last = runs[-1]
    return {"build_s": build, "first_s": runs[0].solve_time_s,
            "solve_s": [r.solve_time_s for r in runs[1:]], "iterations": last.iterations,
            "status": str(last.status), "objective": last.objective,
            "u_knots": np.asarray(last.collocation.u_knots, float)}


def _rockit(scene, solver: str, K: int, degree: int, scheme: str, repeats: int) -> dict:
    """Build the rockit statement once (its first solve creates the NLP solver), then time ``repeats`` solves."""
    rs = rockit_slew(scene, CASE["theta_T"], CASE["T"], CASE["vmax"], CASE["imax"], K=K, degree=degree,
                     scheme=scheme, solver=solver)
    out = {"build_s": rs.build_time_s}
    start = time.perf_counter()
    try:
        rs.solve()
    except RuntimeError as exc:
        lines = [ln for ln in str(exc).splitlines() if ln.strip()]
        reason = next((ln for ln in lines if "Fatrop:" in ln), lines[-1])
        return {**out, "first_s": time.perf_counter() - start, "error": reason[:400]}
    out["first_s"] = rs.solve_time_s
    out["solve_s"] = [rs.solve().solve_time_s for _ in range(repeats)]
    out.update(iterations=rs.iterations, status=rs.status, objective=rs.objective, u_knots=rs.u_knots)
    return out


def main() -> int:
    default_scheme = inspect.signature(optimal_slew).parameters["scheme"].default
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the results as JSON to this path")
    ap.add_argument("--repeats", type=int, default=3, help="timed solves per solver (median reported)")
    ap.add_argument("--scheme", default=default_scheme, choices=("radau", "legendre"),
                    help=f"collocation points (default: optimal_slew's, {default_scheme})")
    ap.add_argument("--K", type=int, default=100, help="intervals")
    ap.add_argument("--degree", type=int, default=3, help="collocation degree")
    ap.add_argument("--rockit-fatrop", action="store_true", help="also try rockit + fatrop (fails, see above)")
    args = ap.parse_args()
    scene = load_scene(CASE["scene"]).with_model(modes=CASE["modes"])
    K, d, sch, n = args.K, args.degree, args.scheme, args.repeats
    print(f"# optimal slew peers, {date.today()}, Python {platform.python_version()}, CasADi {casadi.__version__}, "
          f"rockit {ROCKIT}, {platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.1f}")
    print(f"# {CASE['scene']}, {CASE['modes']} modes, {math.degrees(CASE['theta_T']):g} deg in {CASE['T']:g} s, "
          f"vmax {CASE['vmax']:g} V, imax {CASE['imax']:g} A, K = {K}, degree {d}, {sch}; median of {n} solves")
    rows = {
        "flexarm fatrop": _flexarm(scene, "fatrop", K, d, sch, n, compiled=True),
        "flexarm ipopt": _flexarm(scene, "ipopt", K, d, sch, n, compiled=True),
        "flexarm fatrop (VM)": _flexarm(scene, "fatrop", K, d, sch, n, compiled=False),
        "flexarm ipopt (VM)": _flexarm(scene, "ipopt", K, d, sch, n, compiled=False),
        "rockit ipopt": _rockit(scene, "ipopt", K, d, sch, n),
    }
    if args.rockit_fatrop:
        rows["rockit fatrop"] = _rockit(scene, "fatrop", K, d, sch, n)
    ref = rows["flexarm fatrop"]
    u_ref = ref["u_knots"]
    for r in rows.values():
        if "solve_s" in r:
            r["solve_median_s"] = statistics.median(r["solve_s"])
            r["objective_rel_diff"] = abs(r["objective"] - ref["objective"]) / abs(ref["objective"])
            r["u_knots_max_diff_V"] = float(np.max(np.abs(r.pop("u_knots") - u_ref)))
    print("| solver | build s | first s | solve s (median) | iterations | objective | rel. diff | max dV [V] "
          "| status |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        if "error" in r:
            print(f"| {name} | {r['build_s']:.2f} | {r['first_s']:.2f} | failed | - | - | - | - "
                  f"| {r['error'][:100]} |")
            continue
        print(f"| {name} | {r['build_s']:.2f} | {r['first_s']:.2f} | {r['solve_median_s']:.3f} | {r['iterations']} "
              f"| {r['objective']:.9e} | {r['objective_rel_diff']:.1e} | {r['u_knots_max_diff_V']:.1e} "
              f"| {r['status']} |")
    ratios = {}
    for num, den in (("flexarm ipopt", "flexarm fatrop"), ("rockit ipopt", "flexarm fatrop"),
                     ("flexarm fatrop (VM)", "flexarm fatrop"), ("rockit ipopt", "flexarm fatrop (VM)"),
                     ("rockit fatrop", "flexarm fatrop"), ("rockit ipopt", "flexarm ipopt")):
        if "solve_median_s" in rows.get(num, {}) and "solve_median_s" in rows[den]:
            ratios[f"{num} / {den}"] = rows[num]["solve_median_s"] / rows[den]["solve_median_s"]
    for key, value in ratios.items():
        print(f"ratio {key}: {value:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "date": str(date.today()), "python": platform.python_version(), "casadi": casadi.__version__,
            "rockit": ROCKIT, "machine": platform.machine(), "cores": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0],
            "case": {**CASE, "K": K, "degree": d, "scheme": sch, "repeats": n},
            "rows": rows, "ratios": ratios}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
