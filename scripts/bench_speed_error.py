"""Speed against error: every model fidelity on four presets, and every integrator on the default scene.

Model axis. Each preset (em-cantilever, em-Ke0.2, jsv-3m, em-payload) is driven by its rigid inverse-dynamics
cycloidal design (made on the preset as it is, i.e. for the motor with its inductance; JSV arm pi/6 in 2 s, the
others pi/4 in 4 s) and simulated over [0, horizon * T] by every fidelity level (RIGID, LIN0, LIN, NL4, NLX),
with and without the motor inductance (voltage drives with L_a > 0), and 1..6 modes, with CVODES-Adams at
rtol 1e-8, atol 1e-10 on a 1 ms output grid. Each is compared with the reference, the highest fidelity (NLX,
8 modes, inductance) integrated by CVODES-BDF at ``--ref-rtol`` (atol 100x smaller): the errors of the tip
deflection and the current (relative to the reference's peak |.|) and of the hub angle [rad], max and RMS, over
the slew [0, T] and the residual phase [T, horizon * T]; the time is the CPU time of the one simulation (the
model build excluded). One Pareto figure per preset (max tip error against CPU time) marks the Pareto front and
where ``fidelity = "auto"`` lands at a tolerance of 1 % (``model.fidelity.choose_fidelity``), with its estimated
error, its actual error against the reference and the difference to the next higher fidelity (the check).

Integrator axis. The default scene as it is (em-cantilever, NL4, 3 modes, inductance), pi/4 in 4 s over 8 s:
CVODES (BDF, Adams) and IDAS at several tolerances, through the CasADi virtual machine and compiled
(model/compiled.py: the first compile of a model structure is counted separately), CasADi's fixed-step RK4
("rk") and Radau collocation at several steps, and scipy's solve_ivp (BDF, Radau, LSODA) with the CasADi
Jacobian on the same right-hand side. Errors: max tip and hub-angle differences against CVODES-BDF at rtol
1e-12 on the same model; times: median CPU seconds of ``--repeat`` runs, all in this one run. Ratios: each
method's time over CVODES-BDF's at equal tip error (interpolated on CVODES-BDF's curve) and compiled over VM at
equal settings.

    python scripts/bench_speed_error.py [--out docs/speed_error] [--figures docs/figures/speed_error]
        [--presets ...] [--modes 1 2 3 4 5 6] [--horizon 1.5] [--ref-rtol 1e-9] [--repeat 3] [--skip-integrators]
        [--jobs 2] [--markdown tables.md] [--from-json]

The presets run in ``--jobs`` worker processes (each simulation is timed by its own process's CPU clock; runs
under 0.5 s are timed as the median of three); the integrator axis runs alone afterwards, so its side-by-side
ratios are not disturbed by the other runs.

Budget (the whole run must take under 10 minutes on the project's 2-core machine): the reference is integrated
at rtol 1e-9, not 1e-12: the 8-mode NLX model costs 20-35 s CPU per preset at 1e-9 and several minutes at
1e-12, and its integration error (~1e-9 m on the tip at 1e-9, by the integrator axis) is three orders below the
smallest model error measured (~1e-6 of the 5e-4 m peak); the residual phase is [T, 1.5 T] by default
(``--horizon 2`` gives the papers' [T, 2T] at a third more time).
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from _bench_common import cpu, design_input, interp_time, machine, scipy_run  # noqa: E402
from model.dynamics import build_model  # noqa: E402
from model.fidelity import choose_fidelity, next_higher  # noqa: E402
from model.scene import MAX_MODES, load_scene  # noqa: E402
from model.simulate import simulate  # noqa: E402

PRESETS = ("em-cantilever", "em-Ke0.2", "jsv-3m", "em-payload")
LEVELS = {"RIGID": {"rigid": True}, "LIN0": {"shortening": "none", "linearized": True},
          "LIN": {"shortening": "none"}, "NL4": {"shortening": "quartic"}, "NLX": {"shortening": "exact"}}
MODEL_AXIS = {"method": "adams", "rtol": 1e-8, "atol": 1e-10}
AUTO_TOLERANCE = 0.01
QUICK_S = 0.5              # model-axis runs faster than this are timed as the median of three
SIGNALS = ("tip_deflection", "theta", "current")
INTEGRATOR_RTOLS = (1e-6, 1e-8, 1e-10)
RK_STEPS = (1e-3, 5e-4, 2.5e-4)
COLLOCATION_STEPS = (1e-3,)
SCIPY_RTOLS = {"BDF": (1e-5, 1e-7), "Radau": (1e-4, 1e-6), "LSODA": (1e-5, 1e-7)}


# ----------------------------------------------------------------------------- model axis

def variants(scene, modes) -> list[dict]:
    """The model grid of a preset: {"level", "modes", "inductance", "scene"} for every level x inductance x N."""
    has_L = scene.drive.kind == "voltage" and scene.motor.L_a > 0
    out = []
    for level, kw in LEVELS.items():
        for ind in ((True, False) if has_L else (scene.model.inductance,)):
            for n in ((1,) if level == "RIGID" else modes):
                s = scene.with_model(**{"modes": n, "inductance": ind, "rigid": False, "linearized": False, **kw})
                out.append({"level": level, "modes": 0 if level == "RIGID" else n, "inductance": ind, "scene": s})
    return out


def signals_of(traj) -> dict:
    """The compared signals of a trajectory (zeros for a rigid arm's tip; None where absent)."""
    names = traj.state_names + traj.output_names
    return {k: (traj[k] if k in names else None) for k in SIGNALS}


def error_table(sig: dict, ref: dict, t: np.ndarray, T: float) -> dict:
    """Errors of the signals against the reference: {signal: {slew_max, slew_rms, residual_max, residual_rms,
    max}}, tip and current relative to the reference's peak |.|, theta in rad."""
    phases = {"slew": t <= T + 1e-9, "residual": t >= T - 1e-9}
    out = {}
    for k in SIGNALS:
        if sig[k] is None or ref[k] is None:
            continue
        scale = 1.0 if k == "theta" else float(np.max(np.abs(ref[k])))
        d = np.abs(sig[k] - ref[k]) / scale
        out[k] = {f"{ph}_{stat}": float(np.max(d[m]) if stat == "max" else np.sqrt(np.mean(d[m] ** 2)))
                  for ph, m in phases.items() for stat in ("max", "rms")}
        out[k]["max"] = float(np.max(d))
    return out


def pareto(points: list[tuple[float, float]]) -> list[bool]:
    """Which (time, error) points are on the Pareto front (no other point is as fast and as accurate)."""
    return [not any((t2 <= t1 and e2 <= e1) and (t2 < t1 or e2 < e1) for t2, e2 in points) for t1, e1 in points]


def timed(fn) -> tuple[float, object]:
    """(CPU s, result) of fn(): one run, or the median of three when one takes under QUICK_S (timer noise)."""
    sec, out = cpu(fn, 1)
    return cpu(fn, 3) if sec < QUICK_S else (sec, out)


def run_preset(name: str, modes, horizon: float, ref_rtol: float) -> dict:
    base = load_scene(name)
    signal, theta_T, T = design_input(base, name)
    t_end = horizon * T
    t_out = np.linspace(0.0, t_end, int(round(t_end * 1000)) + 1)
    ref_scene = base.with_model(modes=MAX_MODES, shortening="exact", inductance=base.model.inductance or (
        base.drive.kind == "voltage" and base.motor.L_a > 0))
    ref_model = build_model(ref_scene)
    ref_cpu, ref_traj = cpu(lambda: simulate(ref_model, signal, t_end, t_out=t_out, rtol=ref_rtol,
                                             atol=ref_rtol * 1e-2), 1)
    ref = signals_of(ref_traj)
    print(f"{name}: reference NLX {MAX_MODES} modes, rtol {ref_rtol:g}: {ref_cpu:.1f} s CPU, "
          f"{ref_traj.message}, {ref_traj.validity.message}", flush=True)
    start = time.process_time()
    auto = choose_fidelity(base.replace("model.fidelity", "auto"), signal, t_end, AUTO_TOLERANCE)
    choose_cpu = time.process_time() - start
    rows, kept = [], {}
    for v in variants(base, modes):
        model = build_model(v["scene"])
        sec, traj = timed(lambda: simulate(model, signal, t_end, t_out=t_out, **MODEL_AXIS))
        sig = signals_of(traj)
        if v["level"] == "RIGID":
            sig["tip_deflection"] = np.zeros_like(t_out)
        row = {"level": v["level"], "modes": v["modes"], "inductance": v["inductance"], "cpu_s": sec,
               "nsteps": traj.stats["nsteps"], "success": traj.success, "valid": traj.valid,
               "errors": error_table(sig, ref, t_out, T) if traj.success else None}
        rows.append(row)
        kept[(v["level"], v["modes"], v["inductance"])] = sig
        tip = row["errors"]["tip_deflection"]["max"] if traj.success else float("nan")
        print(f"  {name} {v['level']:5s} N={v['modes']} L={'y' if v['inductance'] else 'n'}  {sec:7.3f} s  "
              f"tip {tip:.2e}", flush=True)
    front = pareto([(r["cpu_s"], r["errors"]["tip_deflection"]["max"]) for r in rows])
    for r, on in zip(rows, front):
        r["pareto"] = on
    return {"preset": name, "drive": base.drive.kind, "theta_T": theta_T, "T": T, "t_end": t_end,
            "model_axis": dict(MODEL_AXIS),
            "reference": {"level": "NLX", "modes": MAX_MODES, "inductance": ref_scene.model.inductance,
                          "method": "cvodes", "rtol": ref_rtol, "atol": ref_rtol * 1e-2, "cpu_s": ref_cpu,
                          "validity": ref_traj.validity.to_dict()},
            "runs": rows, "auto": auto_point(auto, choose_cpu, rows, kept, ref, t_out, T, signal, t_end)}


def _key(scene) -> tuple:
    return (scene.model.level, scene.model.modes, scene.model.inductance)


def auto_point(choice, choose_cpu, rows, kept, ref, t_out, T, signal, t_end) -> dict:
    """Where fidelity "auto" lands: the chosen grid point (simulated here if it is outside the grid), its actual
    error against the reference and its difference to the next higher fidelity."""
    out = {"choice": choice.to_dict(), "choose_cpu_s": choose_cpu}
    for label, scene in (("chosen", choice.scene), ("higher", next_higher(choice.scene))):
        if _key(scene) not in kept:
            sec, traj = timed(lambda: simulate(scene, signal, t_end, t_out=t_out, **MODEL_AXIS))
            kept[_key(scene)] = signals_of(traj)
            out[f"{label}_cpu_s"] = sec
        else:
            out[f"{label}_cpu_s"] = next(r["cpu_s"] for r in rows if (r["level"], r["modes"], r["inductance"])
                                         == _key(scene))
    chosen, higher = kept[_key(choice.scene)], kept[_key(next_higher(choice.scene))]
    out["actual_error"] = error_table(chosen, ref, t_out, T)["tip_deflection"]["max"]
    out["check_difference"] = error_table(chosen, higher, t_out, T)["tip_deflection"]["max"]
    return out


LEVEL_COLOURS = {"RIGID": "k", "LIN0": "tab:purple", "LIN": "tab:blue", "NL4": "tab:green", "NLX": "tab:red"}


def pareto_figure(res: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    rows = res["runs"]
    for r in rows:
        e = r["errors"]["tip_deflection"]["max"]
        ax.scatter(r["cpu_s"], e, c=LEVEL_COLOURS[r["level"]], marker="o" if r["inductance"] else "s",
                   s=28, alpha=0.85, edgecolors="none")
        if r["level"] != "RIGID":
            ax.annotate(str(r["modes"]), (r["cpu_s"], e), fontsize=6, xytext=(2, 2), textcoords="offset points")
    front = sorted((r["cpu_s"], r["errors"]["tip_deflection"]["max"]) for r in rows if r["pareto"])
    ax.plot(*zip(*front), "k--", lw=0.8, label="Pareto front")
    a = res["auto"]
    ax.scatter(a["chosen_cpu_s"], a["actual_error"], marker="*", s=220, facecolors="none", edgecolors="orange",
               linewidths=1.6, label=f"auto, tol {AUTO_TOLERANCE:g}: {a['choice']['level']} {a['choice']['modes']} "
                                     f"modes{'' if a['choice']['inductance'] else ', no L'}")
    ax.axhline(AUTO_TOLERANCE, color="orange", lw=0.6, ls=":")
    for level, c in LEVEL_COLOURS.items():
        ax.scatter([], [], c=c, marker="o", label=level)
    ax.scatter([], [], c="gray", marker="s", label="without inductance")
    ax.set(xscale="log", yscale="log", xlabel="CPU time of one simulation [s]",
           ylabel="max |tip error| / peak |tip| (reference: NLX, 8 modes)",
           title=f"{res['preset']}: speed against error (labels: modes)")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- integrator axis

def integrator_axis(repeat: int) -> dict:
    scene = load_scene("em-cantilever")
    model = build_model(scene)
    signal, theta_T, T = design_input(scene, "em-cantilever")
    t_end = 2 * T
    t_out = np.linspace(0.0, t_end, int(round(t_end * 1000)) + 1)
    ref = simulate(model, signal, t_end, t_out=t_out, rtol=1e-12, atol=1e-14).x
    k_tip, k_th = model.output_index("tip_deflection"), model.index("theta")
    y_ref = np.array(model.output.map(t_out.size)(ref.T, signal(t_out).T, model.p)).T[:, k_tip]

    def errors(x):
        y = np.array(model.output.map(t_out.size)(x.T, signal(t_out).T, model.p)).T[:, k_tip]
        return {"err_tip_m": float(np.max(np.abs(y - y_ref))),
                "err_theta_rad": float(np.max(np.abs(x[:, k_th] - ref[:, k_th])))}

    start = time.perf_counter()
    simulate(model, signal, 0.01, compiled=True)
    compile_s = time.perf_counter() - start           # ~0 (cache hit) unless this structure was never compiled
    rows = []

    def record(label, setting, fn, n):
        sec, out = cpu(fn, n)
        x = out.x if hasattr(out, "x") else out
        rows.append({"method": label, "setting": setting, "cpu_s": sec, "repeats": n,
                     "nsteps": out.stats["nsteps"] if hasattr(out, "stats") else None, **errors(x)})
        print(f"  {label:24s} {setting:>8g}  {sec:7.3f} s  tip {rows[-1]['err_tip_m']:.2e} m", flush=True)

    for method in ("cvodes", "adams", "idas"):
        for comp in ((False, True) if method != "idas" else (False,)):
            for rtol in INTEGRATOR_RTOLS:
                record(f"casadi-{method}" + ("-compiled" if comp else ""), rtol,
                       lambda: simulate(model, signal, t_end, t_out=t_out, rtol=rtol, atol=rtol * 1e-2,
                                        method=method, compiled=comp), 1 if rtol < 1e-9 else repeat)
    for method, steps in (("rk", RK_STEPS), ("collocation", COLLOCATION_STEPS)):
        for h in steps:
            record(f"casadi-{method}", h, lambda: simulate(model, signal, t_end, t_out=t_out, method=method,
                                                           max_step=h), 1 if method == "collocation" else repeat)
    for method, rtols in SCIPY_RTOLS.items():
        for rtol in rtols:
            record(f"scipy-{method}", rtol, lambda: scipy_run(model, signal, method, rtol, t_out, (0.0, T, t_end)),
                   1)
    base = [(r["err_tip_m"], r["cpu_s"]) for r in rows if r["method"] == "casadi-cvodes"]
    ratios = {}
    for label in dict.fromkeys(r["method"] for r in rows):
        vals = [r["cpu_s"] / t for r in rows if r["method"] == label
                if (t := interp_time(base, r["err_tip_m"])) is not None]
        ratios[label] = float(np.median(vals)) if vals else None
    vm_vs_compiled = {}
    for method in ("cvodes", "adams"):
        vm = {r["setting"]: r["cpu_s"] for r in rows if r["method"] == f"casadi-{method}"}
        co = {r["setting"]: r["cpu_s"] for r in rows if r["method"] == f"casadi-{method}-compiled"}
        vm_vs_compiled[method] = {str(k): vm[k] / co[k] for k in vm}
    return {"scene": "em-cantilever (NL4, 3 modes, inductance)", "theta_T": theta_T, "T": T, "t_end": t_end,
            "reference": "casadi-cvodes rtol 1e-12, atol 1e-14, same model", "first_compile_wall_s": compile_s,
            "runs": rows, "time_over_cvodes_at_equal_tip_error": ratios, "vm_time_over_compiled": vm_vs_compiled}


def integrator_figure(res: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    for label in dict.fromkeys(r["method"] for r in res["runs"]):
        pts = sorted((r["cpu_s"], r["err_tip_m"]) for r in res["runs"] if r["method"] == label)
        ax.plot(*zip(*pts), "o-" if label.startswith("casadi") else "s--", ms=4, lw=1, label=label)
    ax.set(xscale="log", yscale="log", xlabel="CPU time [s] (median)", ylabel="max |tip error| [m]",
           title="em-cantilever NL4 3 modes, 8 s: integrators (reference CVODES rtol 1e-12)")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- report

def _cell(rows, level, n, ind) -> str:
    r = next((r for r in rows if (r["level"], r["modes"], r["inductance"]) == (level, n, ind)), None)
    if r is None:
        return "-"
    if not r["success"]:
        return "failed"
    mark = "**" if r["pareto"] else ""
    return f"{mark}{r['errors']['tip_deflection']['max']:.1e} / {r['cpu_s']:.2g} s{mark}"


def markdown(presets: list[dict], integ: dict | None) -> str:
    """The BENCHMARKS.md tables of a run (max tip error relative to the peak / CPU s; bold: Pareto front)."""
    lines = []
    for res in presets:
        rows, modes = res["runs"], sorted({r["modes"] for r in res["runs"] if r["modes"]})
        ref = res["reference"]
        lines += [f"### {res['preset']}: {np.degrees(res['theta_T']):.0f} deg in {res['T']:g} s, simulated to "
                  f"{res['t_end']:g} s",
                  "", f"Reference NLX, {ref['modes']} modes"
                      + (", inductance" if res["drive"] == "voltage" and ref["inductance"] else "")
                      + f", CVODES-BDF rtol {ref['rtol']:g}: {ref['cpu_s']:.1f} s CPU. Cells: max |tip error| / peak |tip| over the run, "
                      "CPU s of one simulation (Adams, rtol 1e-8); bold: on the Pareto front.", "",
                  "| level | inductance | " + " | ".join(f"N = {n}" for n in modes) + " |",
                  "|---|---|" + "---|" * len(modes)]
        for level in LEVELS:
            for ind in dict.fromkeys(r["inductance"] for r in rows):
                cells = [_cell(rows, level, 0, ind)] if level == "RIGID" else [_cell(rows, level, n, ind)
                                                                               for n in modes]
                label = ("yes" if ind else "no") if res["drive"] == "voltage" else "-"
                lines.append(f"| {level} | {label} | " + " | ".join(cells) + " |")
        a, c = res["auto"], res["auto"]["choice"]
        ind = (", inductance " + ("yes" if c["inductance"] else "no")) if res["drive"] == "voltage" else ""
        lines += ["", f"fidelity auto at tolerance {c['tolerance']:g}: **{c['level']}, {c['modes']} modes{ind}** "
                      f"(chosen in {a['choose_cpu_s']:.2g} s CPU); estimated "
                      f"error {c['estimated_error']:.2g}, actual against the reference {a['actual_error']:.2g}, "
                      f"difference to the next higher fidelity (the check) {a['check_difference']:.2g}; "
                      f"{a['chosen_cpu_s']:.2g} s CPU a simulation.", ""]
        worst = {k: max(r["errors"][k]["residual_max"] for r in rows if r["success"] and k in r["errors"]
                        and r["level"] != "RIGID" and r["modes"] == max(modes))
                 for k in ("theta", "current") if any(k in (r["errors"] or {}) for r in rows)}
        if worst:
            lines += ["Largest residual-phase errors at N = " + f"{max(modes)}: "
                      + ", ".join(f"{k} {v:.2g}" + (" rad" if k == "theta" else " of the peak")
                                  for k, v in worst.items()), ""]
    if integ:
        lines += [f"### Integrators: {integ['scene']}, {np.degrees(integ['theta_T']):.0f} deg in {integ['T']:g} s, "
                  f"{integ['t_end']:g} s", "",
                  f"Reference: {integ['reference']}. First compile of the model: "
                  f"{integ['first_compile_wall_s']:.1f} s wall (gcc; ~0 on a cache hit).", "",
                  "| method | rtol or step [s] | CPU s (median) | repeats | steps | max tip error [m] | "
                  "max hub-angle error [rad] |", "|---|---|---|---|---|---|---|"]
        for r in integ["runs"]:
            lines.append(f"| {r['method']} | {r['setting']:g} | {r['cpu_s']:.3g} | {r['repeats']} | "
                         f"{r['nsteps'] if r['nsteps'] is not None else ''} | {r['err_tip_m']:.2e} | "
                         f"{r['err_theta_rad']:.2e} |")
        lines += ["", "| method | CPU time over CVODES-BDF's at equal tip error (median) |", "|---|---|"]
        lines += [f"| {k} | {'-' if v is None else format(v, '.3g')} |"
                  for k, v in integ["time_over_cvodes_at_equal_tip_error"].items()]
        lines += ["", "| VM time / compiled time at equal settings | " + " | ".join(
            f"rtol {k}" for k in next(iter(integ["vm_time_over_compiled"].values()))) + " |",
                  "|---|" + "---|" * len(next(iter(integ["vm_time_over_compiled"].values())))]
        lines += [f"| CVODES-{'BDF' if m == 'cvodes' else 'Adams'} | " + " | ".join(f"{v:.2g}" for v in d.values())
                  + " |" for m, d in integ["vm_time_over_compiled"].items()]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/speed_error")
    ap.add_argument("--figures", default="docs/figures/speed_error")
    ap.add_argument("--presets", nargs="*", default=list(PRESETS))
    ap.add_argument("--modes", nargs="*", type=int, default=[1, 2, 3, 4, 5, 6])
    ap.add_argument("--horizon", type=float, default=1.5, help="simulate over [0, horizon * T] (default 1.5)")
    ap.add_argument("--ref-rtol", type=float, default=1e-9, help="reference rtol (atol 100x smaller)")
    ap.add_argument("--repeat", type=int, default=3, help="repeats of the integrator axis (median)")
    ap.add_argument("--skip-integrators", action="store_true")
    ap.add_argument("--jobs", type=int, default=2, help="presets run in this many processes (default 2)")
    ap.add_argument("--markdown", help="also write the report tables (markdown) to this file")
    ap.add_argument("--from-json", action="store_true", help="only re-render figures and tables from --out")
    args = ap.parse_args()
    out, figs = Path(args.out), Path(args.figures)
    out.mkdir(parents=True, exist_ok=True)
    figs.mkdir(parents=True, exist_ok=True)
    start, wall = time.process_time(), time.perf_counter()
    info, integ = machine(), None
    if args.from_json:
        presets = [json.loads((out / f"{name}.json").read_text()) for name in args.presets]
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            run = functools.partial(run_preset, modes=args.modes, horizon=args.horizon, ref_rtol=args.ref_rtol)
            presets = list(pool.map(run, args.presets))
        for res in presets:
            res["machine"] = info
            (out / f"{res['preset']}.json").write_text(json.dumps(res, indent=1) + "\n")
    for res in presets:
        pareto_figure(res, figs / f"pareto_{res['preset']}.png")
    if args.from_json and (out / "integrators.json").exists():
        integ = json.loads((out / "integrators.json").read_text())
    elif not args.skip_integrators and not args.from_json:
        print("integrators: em-cantilever NL4 3 modes", flush=True)
        integ = {**integrator_axis(args.repeat), "machine": info}
        (out / "integrators.json").write_text(json.dumps(integ, indent=1) + "\n")
    if integ:
        integrator_figure(integ, figs / "integrators.png")
    if args.markdown:
        Path(args.markdown).write_text(markdown(presets, integ))
    print(f"total: {time.perf_counter() - wall:.0f} s wall ({time.process_time() - start:.0f} s CPU in the main "
          "process)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
