"""Benchmark of ``flexarm identify`` against the issue's targets, and the identify-then-design loop.

Targets: data simulated by a different model than the fitted one (``ocp.verify.high_fidelity`` of em-Ke0.2:
6 modes, exact shortening) under the rigid cycloidal voltage of 45 deg in 2 s (designed on the initial guess),
6 s at 1 kHz, with white noise (current 1 mA, angle 1e-5 rad); the initial guess 10 % low in EI and 25 % high in
K_e; fitted: arm.EI and root.K_e on the 2-mode model. Reported: errors against the truth, whether the truth lies
in the 95 % intervals, f1 against the truth model's first coupled frequency, and the wall time (median of
``--repeat`` fits, all in this run; also the CPU time, which other work on the machine does not inflate), once from (theta, current) and once from the current alone.

Loop: data from the truth em-Ke0.2 with EI 10 % above the preset (the 6-mode exact model), identified from the
preset; then ``optimal_slew`` of 0.785398 rad in 2.2 s (24 V, 10 A) on the identified scene and on the preset, both
re-simulated on the truth model (``ocp.verify.verify``): the residual tip amplitudes and their ratio. With
``--robust`` also the robust slew over the identified ``robust_band``.

    python scripts/bench_identify.py [--repeat 3] [--robust] [--loop-only | --targets-only] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np

from model.analysis import coupled_frequencies
from model.dynamics import build_model
from model.scene import load_scene
from ocp.identify import identify
from ocp.inverse import rigid_design
from ocp.measurements import Measurements, simulated_measurements
from ocp.profiles import make_profile
from ocp.verify import high_fidelity, verify

NOISE = {"theta": 1e-5, "current": 1e-3}
THETA_SLEW, T_SLEW = 0.785398, 2.2


def f1_hz(scene) -> float:
    return float(coupled_frequencies(build_model(scene))[0] / (2 * math.pi))


def make_data(truth, guess, seed: int = 0):
    signal = rigid_design(guess, make_profile("cycloidal", math.radians(45.0), 2.0)).signal
    t = np.linspace(0.0, 6.0, 6001)
    return simulated_measurements(truth, signal, t, NOISE, seed=seed, rtol=1e-9)


def fit_report(label, guess, data, truth_values, f1_true, repeat):
    walls, cpus, result = [], [], None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        result = identify(guess, data, ",".join(truth_values))
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    row = {"case": label, "status": result.status, "iterations": result.iterations,
           "simulations": result.simulations, "wall_s_median": statistics.median(walls), "walls_s": walls,
           "cpu_s_median": statistics.median(cpus), "cpus_s": cpus,
           "f1_hz": result.f1_hz, "f1_true_hz": f1_true, "f1_error": result.f1_hz / f1_true - 1,
           "f1_std_hz": result.f1_std_hz, "f1_from_current_hz": result.f1_from_current_hz,
           "f1_from_current_error": (None if result.f1_from_current_hz is None
                                     else result.f1_from_current_hz / f1_true - 1),
           "robust_band": result.robust_band, "rms_residual": result.rms_residual, "message": result.message}
    for k, (name, true) in enumerate(truth_values.items()):
        lo, hi = result.ci95[k]
        row[name] = {"value": float(result.value[k]), "error": float(result.value[k] / true - 1),
                     "std": float(result.std[k]), "ci95": [float(lo), float(hi)], "truth_inside": bool(lo <= true <= hi)}
    print(f"{label}: {result.status}, {result.iterations} iterations, {result.simulations} simulations, "
          f"wall {row['wall_s_median']:.1f} s, CPU {row['cpu_s_median']:.1f} s (medians of {repeat})")
    for name in truth_values:
        r = row[name]
        print(f"  {name:<9} {r['value']:.6g} error {100 * r['error']:+.3f} % std {r['std']:.3g} "
              f"truth in ci95: {r['truth_inside']}")
    print(f"  f1 {result.f1_hz:.5f} Hz error {100 * row['f1_error']:+.4f} %; from the current "
          + ("-" if result.f1_from_current_hz is None else f"{result.f1_from_current_hz:.5f} Hz error "
             f"{100 * row['f1_from_current_error']:+.4f} %"))
    return row, result


def loop(robust: bool):
    from ocp.slew import optimal_slew
    preset = load_scene("em-Ke0.2")
    truth = high_fidelity(preset.replace("arm.EI", 75.0 * 1.1))
    data = make_data(truth, preset, seed=1)
    t0 = time.perf_counter()
    result = identify(preset, data, "arm.EI,root.K_e")
    wall = time.perf_counter() - t0
    out = {"identify_wall_s": wall, "values": {f.name: float(v) for f, v in zip(result.fields, result.value)},
           "status": result.status, "robust_band": result.robust_band}
    designs = {"preset": preset, "identified": result.scene}
    for label, scene in designs.items():
        t0 = time.perf_counter()
        slew = optimal_slew(scene, THETA_SLEW, T_SLEW, vmax=24.0, imax=10.0)
        check = verify(truth, slew.signal, T_SLEW, THETA_SLEW)
        out[label] = {"residual_amplitude_m": check.metrics.residual_amplitude, "design_s": time.perf_counter() - t0}
    if robust:
        from ocp.robust import parse_robust
        t0 = time.perf_counter()
        slew = optimal_slew(result.scene, THETA_SLEW, T_SLEW, vmax=24.0, imax=10.0,
                            robust=parse_robust(result.robust_band, result.scene))
        check = verify(truth, slew.signal, T_SLEW, THETA_SLEW)
        out["identified_robust"] = {"residual_amplitude_m": check.metrics.residual_amplitude,
                                    "design_s": time.perf_counter() - t0}
    out["ratio_preset_over_identified"] = (out["preset"]["residual_amplitude_m"]
                                           / out["identified"]["residual_amplitude_m"])
    print(f"loop: truth EI 82.5, K_e 0.2; identified {out['values']} ({result.status}, {wall:.1f} s), band {result.robust_band}")
    for label in ("preset", "identified", "identified_robust"):
        if label in out:
            print(f"  slew designed on {label:<18} residual on the truth {out[label]['residual_amplitude_m']:.3e} m "
                  f"(design + verify {out[label]['design_s']:.1f} s)")
    print(f"  preset / identified = {out['ratio_preset_over_identified']:.1f}x")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--robust", action="store_true", help="also the robust slew over the identified band")
    ap.add_argument("--loop-only", action="store_true", help="only the identify-then-design loop")
    ap.add_argument("--targets-only", action="store_true", help="only the targets, not the loop")
    ap.add_argument("--json")
    args = ap.parse_args()
    if args.loop_only:
        report = {"loop": loop(args.robust)}
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(report, fh, indent=2)
        return
    preset = load_scene("em-Ke0.2")
    truth = high_fidelity(preset)
    guess = preset.replace("arm.EI", 75.0 * 0.9).replace("root.K_e", 0.25)
    t0 = time.perf_counter()
    data = make_data(truth, guess)
    print(f"data: {truth.name} (6 modes, exact shortening), 6 s at 1 kHz, generated in {time.perf_counter() - t0:.1f} s")
    truth_values = {"arm.EI": 75.0, "root.K_e": 0.2}
    f1_true = f1_hz(truth)
    rows = [fit_report("theta+current", guess, data, truth_values, f1_true, args.repeat)[0]]
    current = Measurements.of(data.t, data.drive.values, ("current",), data["current"][:, None])
    rows.append(fit_report("current only", guess, current, truth_values, f1_true, args.repeat)[0])
    report = {"targets": rows, "loop": None if args.targets_only else loop(args.robust)}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)


if __name__ == "__main__":
    main()
