"""The optimal slew against the baselines on every preset's own manoeuvre and the hard case (issue 11's target).

For each case: the rigid cycloid and the ZV / ZVD / EI shaped cycloids (``ocp.baselines.baselines``, tuned to the
drive-connected first mode) and the optimal design (``ocp.slew.optimal_slew`` with its defaults), each
re-simulated on the scene and on its high-fidelity scene (``ocp.verify.high_fidelity``: 3 more modes, exact
shortening). Per design: residual amplitude [m] on both scenes, as % of the rigid cycloid's, the limit verdict
on the scene's re-simulation (``Verification.limit_verdict``) and the wall time (design + both verifications).
The target: the optimal residual is no larger than the best within-limits baseline's, on both scenes.

    nice python scripts/bench_presets_vs_baselines.py [--only CASE ...] [--json docs/bench_presets_vs_baselines.json]

A run with ``--only`` updates those cases' rows of the JSON file and keeps the others (so cases can be run by
several processes, or re-run alone); ``--parts optimal`` re-runs the optimal designs only and keeps the stored
baselines (which do not depend on the optimiser's settings).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from datetime import date, datetime, timezone
from pathlib import Path

import casadi

from model.scene import load_scene
from ocp.baselines import BASELINES, baselines
from ocp.collocation import DEGREES, MAX_K
from ocp.slew import DEFAULT_WEIGHTS, optimal_slew
from ocp.verify import high_fidelity, verify

ROOT = Path(__file__).resolve().parents[1]
EM = {"angle_deg": 45.0, "T": 4.0, "vmax": 24.0, "imax": 10.0}
JSV = {"angle_deg": 30.0, "T": 2.0, "vmax": None, "imax": None}
CASES = {
    **{name: {"preset": name, **EM} for name in ("em-cantilever", "em-cantilever-eta45", "em-Ke0.2",
                                                 "em-Ke0.2-eta45", "em-Ke100-eta45", "em-payload")},
    "jsv-1m": {"preset": "jsv-1m", **JSV},
    "jsv-3m": {"preset": "jsv-3m", **JSV},
    "lab-link": {"preset": "lab-link", "angle_deg": 90.0, "T": 0.6, "vmax": 10.0, "imax": 1.0},
    "em-Ke0.2 2.2 s (hard)": {"preset": "em-Ke0.2", **{**EM, "T": 2.2}},
}
"""Every preset's own manoeuvre (em-*: 45 deg in 4 s at 24 V / 10 A; jsv: 30 deg in 2 s, torque, no limits;
lab-link: 90 deg in 0.6 s at 10 V / 1 A) and the hard case em-Ke0.2 in 2.2 s."""


def _entry(scene, hifi, signal, T, theta, vmax, imax, design_s):
    start = time.perf_counter()
    v = {"same": verify(scene, signal, T, theta), "high_fidelity": verify(hifi, signal, T, theta)}
    return {"residual_same": v["same"].metrics.residual_amplitude,
            "residual_high_fidelity": v["high_fidelity"].metrics.residual_amplitude,
            "within_limits": v["same"].limit_verdict(vmax, imax).within_limits,
            "wall_s": design_s + time.perf_counter() - start}


def run_case(name: str, parts=("baselines", "optimal"), only_baselines=None) -> dict:
    """The designs of ``parts`` of one case: {design: {residual_same, residual_high_fidelity, within_limits,
    wall_s, ...}}; the baselines named in ``only_baselines`` (default: every one ``baselines`` gives)."""
    c = CASES[name]
    scene, theta, T = load_scene(c["preset"]), math.radians(c["angle_deg"]), c["T"]
    hifi = high_fidelity(scene)
    designs = {}
    if "baselines" in parts:
        start = time.perf_counter()
        base = baselines(scene, theta, T, c["vmax"], c["imax"])
        base_s = (time.perf_counter() - start) / len(base)
        for key, b in base.items():
            if only_baselines and key not in only_baselines:
                continue
            designs[key] = {**_entry(scene, hifi, b.signal, T, theta, c["vmax"], c["imax"], base_s), **b.tuning}
            print(f"  {name}: {key} done", flush=True)
    if "optimal" in parts:
        designs["optimal"] = _optimal(scene, theta, T, c["vmax"], c["imax"])
    return designs


def judge(name: str, designs: dict) -> dict:
    """A case's row: its designs and, once both the rigid and the optimal design are in, the residuals as % of the
    rigid design's, the best within-limits baseline and whether the optimal design is no worse, per scene."""
    row = {"case": name, **CASES[name], "designs": designs}
    if "optimal" not in designs or "rigid" not in designs:
        return row
    rigid = designs["rigid"]
    for which in ("same", "high_fidelity"):
        for d in designs.values():
            d[f"percent_of_rigid_{which}"] = 100.0 * d[f"residual_{which}"] / rigid[f"residual_{which}"]
        ok = {k: d[f"residual_{which}"] for k, d in designs.items() if k != "optimal" and d["within_limits"]}
        best = min(ok, key=ok.get) if ok else None
        row[f"best_baseline_{which}"] = best
        row[f"optimal_wins_{which}"] = bool(designs["optimal"]["within_limits"]) and (
            best is None or designs["optimal"][f"residual_{which}"] <= ok[best])
    return row


def _optimal(scene, theta, T, vmax, imax) -> dict:
    start = time.perf_counter()
    res = optimal_slew(scene, theta, T, vmax, imax)
    return {
        "residual_same": res.verification["same"].metrics.residual_amplitude,
        "residual_high_fidelity": res.verification["high_fidelity"].metrics.residual_amplitude,
        "within_limits": res.within_limits, "wall_s": time.perf_counter() - start,
        "K": res.K, "degree": res.degree, "status": res.status, "iterations": res.iterations,
        "solver": res.solver, "solve_s": res.total_solve_time_s, "mesh_resolved": res.mesh_resolved,
        "note": res.note, "f_same_hz": res.verification["same"].metrics.residual_frequency_hz,
        "f_high_fidelity_hz": res.verification["high_fidelity"].metrics.residual_frequency_hz}


def table(rows: list[dict]) -> str:
    names = list(BASELINES) + sorted({k for r in rows for k in r["designs"]} - set(BASELINES) - {"optimal"})
    names.append("optimal")
    rows = [r for r in rows if "optimal_wins_same" in r]
    lines = ["| case | " + " | ".join(f"{n} same / hi-fi [% rigid]" for n in names)
             + " | rigid [m] same / hi-fi | optimal K, deg | optimal wall [s] | wins same / hi-fi |",
             "|---|" + "---|" * len(names) + "---|---|---|---|"]
    for r in rows:
        d = r["designs"]
        cells = []
        for n in names:
            if n not in d:
                cells.append("-")
                continue
            e = d[n]
            mark = "" if e["within_limits"] else " (over limits)"
            cells.append(f"{e['percent_of_rigid_same']:.3g} / {e['percent_of_rigid_high_fidelity']:.3g}{mark}")
        o = d["optimal"]
        lines.append(f"| {r['case']} | " + " | ".join(cells)
                     + f" | {d['rigid']['residual_same']:.3g} / {d['rigid']['residual_high_fidelity']:.3g}"
                     + f" | {o['K']}, {o['degree']} | {o['wall_s']:.0f} | "
                     + f"{'yes' if r['optimal_wins_same'] else 'NO'} / "
                     + f"{'yes' if r['optimal_wins_high_fidelity'] else 'NO'} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(ROOT / "docs" / "bench_presets_vs_baselines.json"))
    ap.add_argument("--only", nargs="*", default=None, help=f"case names (default: all of {list(CASES)})")
    ap.add_argument("--parts", nargs="*", default=["baselines", "optimal"], choices=["baselines", "optimal"],
                    help="designs to compute; the others are kept from the JSON file (the baselines do not depend "
                         "on the optimiser's settings)")
    ap.add_argument("--baselines", nargs="*", default=None,
                    help="verify only these baselines (default: all that ocp.baselines.baselines designs)")
    args = ap.parse_args()
    names = args.only or list(CASES)
    for n in names:
        if n not in CASES:
            ap.error(f"--only {n!r}: not a case ({', '.join(CASES)})")
    path = Path(args.json)

    def stored() -> dict:       # re-read before each write: another process may have added designs
        return {r["case"]: r for r in json.loads(path.read_text())["rows"]} if path.exists() else {}
    header = {"date": str(date.today()), "python": platform.python_version(), "casadi": casadi.__version__,
              "machine": platform.machine(), "weights": DEFAULT_WEIGHTS, "degrees": list(DEGREES), "max_K": MAX_K}
    for name in names:
        designs = run_case(name, args.parts, args.baselines)
        rows = stored()
        row = judge(name, {**rows.get(name, {}).get("designs", {}), **designs})
        row["finished_utc"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        rows[name] = row
        ordered = [rows[n] for n in CASES if n in rows]
        path.write_text(json.dumps({**header, "rows": ordered}, indent=1, default=float) + "\n")
        if "optimal_wins_same" in row:
            print(table([row]).splitlines()[-1], flush=True)
    rows = stored()
    ordered = [rows[n] for n in CASES if n in rows]
    print(f"# presets vs baselines, {date.today()}, Python {platform.python_version()}, CasADi {casadi.__version__}")
    print(table(ordered))
    return 0 if all(r.get("optimal_wins_same") and r.get("optimal_wins_high_fidelity") for r in ordered) else 1


if __name__ == "__main__":
    raise SystemExit(main())
