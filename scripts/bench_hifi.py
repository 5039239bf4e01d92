"""One high-fidelity verification (``ocp.verify.high_fidelity``: 3 more modes, exact shortening) per preset, three
ways side by side: NLX on the single n_g-point rule in CasADi's virtual machine ("before"), on its panel rule
(``model.lagrangian.nlx_tables``) in the virtual machine ("after"), and as ``ocp.verify.verify`` runs it by default
("verify": ``compiled="auto"``, the right-hand side and the outputs compiled to C, finite-difference Jacobian; its
first run compiles into an empty cache and is reported apart as ``first_run_s``, the time a fresh machine pays once).

For em-Ke0.2 (45 deg in 2.2 s), em-cantilever (45 deg in 4 s) and lab-link (90 deg in 0.6 s): the rigid cycloid
(``ocp.inverse.rigid_design``) verified over [0, 2T] (CVODES BDF, rtol 1e-8, atol 1e-10): a first run of each (it
builds the integrator and the ode's Jacobian, or compiles), then the three in turn, ``--repeat`` times each; the
medians of the repeated wall times, the first runs, the CPU seconds (the process's own: steadier than the wall on
a shared machine), the ode's instructions and its Jacobian's, CVODES' steps, and the residual amplitudes.

    nice python scripts/bench_hifi.py [--repeat 3] [--only em-Ke0.2 ...] [--json docs/bench_hifi.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import casadi
import numpy as np

import model.dynamics as dynamics
from model.scene import load_scene
from model.simulate import simulate
from ocp.inverse import rigid_design
from ocp.profiles import make_profile
from ocp.verify import high_fidelity, residual_metrics

ROOT = Path(__file__).resolve().parents[1]
CASES = {"em-Ke0.2": (math.pi / 4, 2.2), "em-cantilever": (math.pi / 4, 4.0), "lab-link": (math.pi / 2, 0.6)}


def hifi_model(scene, panels: bool) -> dynamics.Model:
    """The high-fidelity Model with NLX on the panel rule (the default) or on the single rule."""
    return dynamics.build_model(scene, form="quadrature" if panels else "single-rule")


def _timed(model, signal, T, theta, scene, compiled) -> tuple:
    """(wall s, CVODES steps, residual amplitude [m], trajectory, CPU s) of one verification run over [0, 2T]."""
    start, cpu = time.perf_counter(), time.process_time()
    traj = simulate(model, signal, 2 * T, compiled=compiled)
    residual = residual_metrics(traj, T, theta, scene).residual_amplitude
    return time.perf_counter() - start, traj.stats["nsteps"], residual, traj, time.process_time() - cpu


def run_case(name: str, repeat: int) -> dict:
    theta, T = CASES[name]
    scene = load_scene(name)
    hifi = high_fidelity(scene)
    signal = rigid_design(scene, make_profile("cycloidal", theta, T)).signal
    models = {"before": hifi_model(hifi, False), "after": hifi_model(hifi, True), "verify": hifi_model(hifi, True)}
    compiled = {"before": False, "after": False, "verify": "auto"}
    with tempfile.TemporaryDirectory() as cache:
        os.environ["FLEXARM_CACHE"] = cache     # "verify"'s first run compiles as on a fresh machine
        first = {k: _timed(m, signal, T, theta, hifi, compiled[k])[0] for k, m in models.items()}
        runs = {k: [] for k in models}
        for _ in range(repeat):
            for key, m in models.items():       # in turn, so a drift of the machine's speed hits all alike
                runs[key].append(_timed(m, signal, T, theta, hifi, compiled[key]))
    row = {"theta_T_rad": theta, "T_s": T, "modes": hifi.model.modes}
    for key, m in models.items():
        row[key] = {"wall_s": float(np.median([r[0] for r in runs[key]])), "wall_s_runs": [r[0] for r in runs[key]],
                    "cpu_s": float(np.median([r[4] for r in runs[key]])), "first_run_s": first[key],
                    "nsteps": int(np.median([r[1] for r in runs[key]])), "residual_m": runs[key][-1][2],
                    "ode_instructions": m.ode.n_instructions(),
                    "jacobian_instructions": m.ode.jacobian().n_instructions()}
    tips = [runs[k][-1][3]["tip_deflection"] for k in models]
    row["speedup"] = row["before"]["wall_s"] / row["after"]["wall_s"]
    row["speedup_cpu"] = row["before"]["cpu_s"] / row["after"]["cpu_s"]
    row["residual_difference_m"] = abs(row["after"]["residual_m"] - row["before"]["residual_m"])
    row["max_tip_difference_m"] = float(np.max(np.abs(tips[0] - tips[1])))
    row["verify_speedup_cpu"] = row["after"]["cpu_s"] / row["verify"]["cpu_s"]
    row["verify_residual_difference_m"] = abs(row["verify"]["residual_m"] - row["after"]["residual_m"])
    row["verify_max_tip_difference_m"] = float(np.max(np.abs(tips[2] - tips[1])))
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", nargs="*", default=None, choices=sorted(CASES))
    ap.add_argument("--json", default=str(ROOT / "docs" / "bench_hifi.json"))
    args = ap.parse_args()
    path = Path(args.json)
    out = json.loads(path.read_text()) if path.exists() else {"cases": {}}
    out.update({"casadi": casadi.__version__, "python": platform.python_version(),
                "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M"), "repeat": args.repeat,
                "integrator": "cvodes BDF, rtol 1e-8, atol 1e-10; before/after in the virtual machine, verify as "
                              "ocp.verify.verify runs it (compiled='auto')"})
    for name in args.only or CASES:
        row = run_case(name, args.repeat)
        out["cases"][name] = row
        print(f"{name}: before {row['before']['wall_s']:.2f} s ({row['before']['ode_instructions']} instructions), "
              f"after {row['after']['wall_s']:.2f} s ({row['after']['ode_instructions']}), "
              f"x{row['speedup']:.2f} (CPU {row['before']['cpu_s']:.2f} / {row['after']['cpu_s']:.2f} s, "
              f"x{row['speedup_cpu']:.2f}); residual {row['after']['residual_m']:.6e} m, "
              f"differs by {row['residual_difference_m']:.1e} m, tip by {row['max_tip_difference_m']:.1e} m; verify "
              f"{row['verify']['wall_s']:.2f} s (CPU {row['verify']['cpu_s']:.2f} s, first run with its compile "
              f"{row['verify']['first_run_s']:.1f} s), residual {row['verify']['residual_m']:.6e} m", flush=True)
        path.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
