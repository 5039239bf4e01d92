"""Benchmark: model build time and one 8 s simulation, CVODES against scipy's solve_ivp on the same right-hand side.

The default scene (electromechanical cantilever), NL4, 2 modes, with the rigid inverse-dynamics cycloidal voltage
(pi/4 in 4 s), simulated over 8 s. Every method integrates the same CasADi ``ode`` Function (scipy gets it with
its CasADi Jacobian) in the same two segments [0, T] and [T, 2T] (the input kinks at T). Errors are the max
absolute tip-deflection and hub-angle errors on a 1 ms grid against CVODES at rtol 1e-12. Times are CPU seconds,
median of ``--repeat`` runs, all measured in this one run. "Speed-up at equal error" interpolates each scipy
run's error on our own work-precision curve (log-log), the ratio is scipy's time over ours (median over
the scipy method's tolerances that fall inside our curve's error range).

    python scripts/bench_simulation.py [--repeat 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from _bench_common import cpu, interp_time, scipy_run
from model.dynamics import build_model, clear_model_cache
from model.scene import load_scene
from model.simulate import simulate
from ocp.inverse import design_signal
from ocp.profiles import make_profile

T, THETA_T = 4.0, np.pi / 4
RTOLS = (1e-6, 1e-8, 1e-10)


def build_time(scene, repeat) -> float:
    def build():
        clear_model_cache()
        return build_model(scene)
    return cpu(build, repeat)[0]


def errors(model, x, ref):
    idx_th = model.index("theta")
    y = np.array(model.output.map(x.shape[0])(x.T, 0, model.p)).T
    y_ref = np.array(model.output.map(ref.shape[0])(ref.T, 0, model.p)).T
    k = model.output_index("tip_deflection")
    return float(np.max(np.abs(y[:, k] - y_ref[:, k]))), float(np.max(np.abs(x[:, idx_th] - ref[:, idx_th])))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    scene = load_scene("em-cantilever").with_model(modes=2)
    result = {"scene": "em-cantilever, NL4, 2 modes, inductance", "build_s": {}}
    for n in (1, 2, 3):
        result["build_s"][n] = build_time(scene.with_model(modes=n), args.repeat)
    model = build_model(scene)
    signal = design_signal(scene, make_profile("cycloidal", THETA_T, T))
    t_out = np.linspace(0, 2 * T, 8001)
    ref = simulate(model, signal, 2 * T, t_out=t_out, rtol=1e-12, atol=1e-14).x
    rows = []
    compile_s = cpu(lambda: simulate(model, signal, 0.01, compiled=True), 1)[0]
    result["first_compile_cpu_s"] = compile_s       # zero when the library was already in the cache
    for method, comp in (("cvodes", False), ("adams", False), ("cvodes", True), ("adams", True)):
        for rtol in RTOLS:
            sec, traj = cpu(lambda: simulate(model, signal, 2 * T, t_out=t_out, rtol=rtol, atol=rtol * 1e-2,
                                             method=method, compiled=comp), args.repeat)
            rows.append({"method": f"casadi-{method}" + ("-compiled" if comp else ""), "rtol": rtol, "cpu_s": sec, "nsteps": traj.stats["nsteps"],
                         **dict(zip(("err_tip_m", "err_theta_rad"), errors(model, traj.x, ref)))})
            print(rows[-1])
    for method in ("BDF", "Radau", "LSODA", "DOP853"):
        for rtol in RTOLS:
            sec, x = cpu(lambda: scipy_run(model, signal, method, rtol, t_out, (0.0, T, 2 * T)),
                         1 if rtol < 1e-9 else args.repeat)
            rows.append({"method": f"scipy-{method}", "rtol": rtol, "cpu_s": sec,
                         **dict(zip(("err_tip_m", "err_theta_rad"), errors(model, x, ref)))})
            print(rows[-1])
    result["runs"] = rows
    ratios = {}
    for ours in ("casadi-cvodes", "casadi-adams", "casadi-cvodes-compiled", "casadi-adams-compiled"):
        mine = [(r["err_tip_m"], r["cpu_s"]) for r in rows if r["method"] == ours]
        for method in ("scipy-BDF", "scipy-Radau", "scipy-LSODA", "scipy-DOP853"):
            # at each scipy run's error, our time from our own work-precision curve
            vals = [r["cpu_s"] / t for r in rows if r["method"] == method
                    if (t := interp_time(mine, r["err_tip_m"])) is not None]
            ratios[f"{method} / {ours}"] = float(np.median(vals)) if vals else None
    result["speedup_at_equal_tip_error"] = ratios
    print(json.dumps({"build_s": result["build_s"], "speedup_at_equal_tip_error": ratios}, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)


if __name__ == "__main__":
    main()
