"""Run the two example studies of issue 5 into docs/studies/ (resumable: rerun to finish an interrupted run).

* rigid_vs_optimal.toml: residual vibration of the rigid, ZVD-shaped and optimal slews over payload x K_e
  (the optimal task is dropped, with a note, when ``ocp.slew`` is not available);
* current_vs_tip_frequency.toml: armature-current spectrum peak vs tip vibration frequency over K_e x eta.

Besides each study's own figures (heat maps), writes ``current_vs_tip.png`` (current peak against tip
frequency, the identity line marked) and ``docs/studies/summary.json``.

    python scripts/example_studies/run_examples.py [--workers N] [--dask ADDRESS|local:N] [--only NAME]
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path

import numpy as np

from ocp.study import parse_study
from ocp.study_results import read_results
from ocp.study_run import run_study

HERE = Path(__file__).resolve().parent
DOCS = HERE.parents[1] / "docs" / "studies"
STUDIES = ("rigid_vs_optimal", "current_vs_tip_frequency")


def _f(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def current_vs_tip_figure(rows, path: Path) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = [r for r in rows if r["status"] == "ok"]
    tip = np.array([_f(r["rigid.residual_frequency_hz"]) for r in ok])
    cur = np.array([_f(r["rigid.current_peak_hz"]) for r in ok])
    f1 = np.array([_f(r["f1_hz"]) for r in ok])
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    etas = sorted({r["root.attachment_deg"] for r in ok}, key=float)
    for eta in etas:
        k = [i for i, r in enumerate(ok) if r["root.attachment_deg"] == eta]
        ax.plot(tip[k], cur[k], "o", label=f"eta = {eta} deg")
    lim = [0, np.nanmax(np.r_[tip, cur]) * 1.05]
    ax.plot(lim, lim, "k:", lw=0.8, label="identity")
    ax.set(xlabel="tip residual frequency [Hz]", ylabel="armature-current spectrum peak [Hz]",
           title="current peak vs tip frequency (rigid slews)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    good = np.isfinite(tip) & np.isfinite(cur)
    rel = np.abs(cur[good] - tip[good]) / tip[good]
    return {"cases": int(good.sum()), "max_relative_difference": float(rel.max()),
            "median_relative_difference": float(np.median(rel)),
            "max_tip_vs_f1_relative": float(np.nanmax(np.abs(tip[good] - f1[good]) / f1[good]))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--dask", default=None)
    ap.add_argument("--only", choices=STUDIES, default=None)
    args = ap.parse_args()
    summary_path = DOCS / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    for name in STUDIES if args.only is None else (args.only,):
        data = tomllib.loads((HERE / f"{name}.toml").read_text())
        note = ""
        study = parse_study(data, name=name, root=HERE)
        out = DOCS / name
        run = run_study(study, out, workers=args.workers, dask=args.dask)
        rows = read_results(out / "results.csv")
        entry = {"run": run.to_dict(), "failed_cases": [(r["index"], r["message"]) for r in rows
                                                        if r["status"] != "ok"], "note": note}
        if name == "current_vs_tip_frequency":
            entry["current_vs_tip"] = current_vs_tip_figure(rows, out / "figures" / "current_vs_tip.png")
        if name == "rigid_vs_optimal":
            for task in study.tasks:
                if task != "rigid":
                    ratio = [_f(r[f"{task}.residual_amplitude"]) / _f(r["rigid.residual_amplitude"])
                             for r in rows if r["status"] == "ok"]
                    entry[f"{task}_over_rigid_residual"] = {"median": float(np.nanmedian(ratio)),
                                                            "max": float(np.nanmax(ratio))} if ratio else None
        summary[name] = entry
        print(name, json.dumps({k: v for k, v in entry.items() if k != "run"}, indent=1))
    DOCS.mkdir(parents=True, exist_ok=True)
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
