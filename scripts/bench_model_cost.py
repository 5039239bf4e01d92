"""Cost of the arm's equations of motion: modal (polynomial) form against the quadrature form.

Prints, for em-cantilever and every flexible level x N = 1..8, the instructions of ``model.ode`` (and of its
Jacobian, which the stiff integrators evaluate too) in both forms and the form ``form="auto"`` takes; then times an
8 s simulation of the default scene's rigid design (cycloidal, 45 deg in 4 s; CVODES, rtol 1e-8) of NL4 against
LIN0 at equal modes, side by side in one run (runs interleaved, medians), NL4 in both forms. Writes
docs/bench_model_cost.json.

    python scripts/bench_model_cost.py [--runs 5] [--max-modes 8]
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import casadi as ca

import ocp.inverse
import ocp.profiles
from model.dynamics import build_model
from model.modal_form import POLYNOMIAL_LEVELS, preferred_form
from model.scene import load_scene
from model.simulate import simulate

LEVELS = {"LIN0": dict(shortening="none", linearized=True), "LIN": dict(shortening="none"),
          "NL4": dict(shortening="quartic"), "NLX": dict(shortening="exact")}
OUT = Path(__file__).resolve().parents[1] / "docs" / "bench_model_cost.json"


def instruction_counts(max_modes: int) -> list[dict]:
    scene = load_scene("em-cantilever")
    rows = []
    print(f"{'level':5} {'N':>2} {'quadrature':>11} {'modal':>8} {'jac quad':>9} {'jac modal':>10} "
          f"{'build q [s]':>11} {'build m [s]':>11}  auto")
    for level, kw in LEVELS.items():
        for N in range(1, max_modes + 1):
            sc = scene.with_model(modes=N, **kw)
            row = {"level": level, "modes": N, "auto": preferred_form(level, N)}
            for form in ("quadrature", "modal"):
                if form == "modal" and level not in POLYNOMIAL_LEVELS:
                    continue
                t0 = time.perf_counter()
                m = build_model(sc, form=form)
                row[f"build_{form}_s"] = time.perf_counter() - t0
                row[f"ode_{form}"] = m.ode.n_instructions()
                row[f"jacobian_{form}"] = m.ode.jacobian().n_instructions()
            rows.append(row)
            get = lambda k, f="{:>d}": f.format(row[k]) if k in row else "-"
            print(f"{level:5} {N:>2} {get('ode_quadrature'):>11} {get('ode_modal'):>8} "
                  f"{get('jacobian_quadrature'):>9} {get('jacobian_modal'):>10} "
                  f"{get('build_quadrature_s', '{:.2f}'):>11} {get('build_modal_s', '{:.2f}'):>11}  {row['auto']}",
                  flush=True)
    return rows


def simulation_times(runs: int, modes: tuple[int, ...]) -> list[dict]:
    scene = load_scene()
    signal = ocp.inverse.rigid_design(scene, ocp.profiles.make_profile("cycloidal", 0.785398, 4.0)).signal
    cases = {"LIN0": ("LIN0", "auto"), "NL4": ("NL4", "auto"), "NL4 quadrature": ("NL4", "quadrature"),
             "LIN0 quadrature": ("LIN0", "quadrature")}
    rows = []
    print(f"\n8 s simulation, default scene, CVODES rtol 1e-8, medians of {runs} interleaved runs [s]")
    for N in modes:
        models = {k: build_model(scene.with_model(modes=N, **LEVELS[lvl]), form=f) for k, (lvl, f) in cases.items()}
        for m in models.values():                      # warm-up: builds and caches the integrators
            simulate(m, signal, 8.0, rtol=1e-8)
        times = {k: [] for k in models}
        steps = {}
        for _ in range(runs):
            for k, m in models.items():
                tr = simulate(m, signal, 8.0, rtol=1e-8)
                times[k].append(tr.stats["wall_time_s"])
                steps[k] = tr.stats["nsteps"]
        med = {k: statistics.median(v) for k, v in times.items()}
        row = {"modes": N, "median_s": med, "steps": steps, "runs_s": times,
               "ratio_NL4_to_LIN0": med["NL4"] / med["LIN0"],
               "ratio_NL4_quadrature_to_LIN0": med["NL4 quadrature"] / med["LIN0"],
               "ratio_NL4_to_LIN0_quadrature": med["NL4"] / med["LIN0 quadrature"],
               "speedup_NL4_modal_vs_quadrature": med["NL4 quadrature"] / med["NL4"]}
        rows.append(row)
        print(f"N={N}: LIN0 {med['LIN0']:.3f}  NL4 {med['NL4']:.3f}  NL4 quadrature {med['NL4 quadrature']:.3f}"
              f"  LIN0 quadrature {med['LIN0 quadrature']:.3f}  NL4/LIN0 {row['ratio_NL4_to_LIN0']:.2f}"
              f" (NL4/LIN0 both quadrature {row['ratio_NL4_quadrature_to_LIN0'] * med['LIN0'] / med['LIN0 quadrature']:.2f};"
              f" NL4 modal/LIN0 quadrature {row['ratio_NL4_to_LIN0_quadrature']:.2f});"
              f"  NL4 modal speed-up {row['speedup_NL4_modal_vs_quadrature']:.2f}x; steps {steps}", flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--max-modes", type=int, default=8)
    ap.add_argument("--sim-modes", type=int, nargs="+", default=[1, 2, 3])
    args = ap.parse_args()
    counts = instruction_counts(args.max_modes)
    sims = simulation_times(args.runs, tuple(args.sim_modes))
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps({"scene": "em-cantilever", "casadi": ca.__version__, "python": platform.python_version(),
                               "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
                               "instructions": counts, "simulation_8s": sims}, indent=1) + "\n")
    print(f"\nwrote {OUT}")


if __name__ == "__main__":
    main()
