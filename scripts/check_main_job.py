"""The main job on every preset, and the issue's negative slew: does each optimal design pass its verdict?

    python scripts/check_main_job.py [--json docs/main_job_presets.json] [--presets a,b] [--insensitivity-points N]

Runs ``flexarm slew em-Ke0.2 --angle-deg -45 --time 2.2 --vmax 24 --imax 10`` and ``flexarm slew PRESET`` (the
default request: 45 deg in 4 s at the scene's limits) for every preset, each as its own process (what a user
runs), and records per run: exit status, wall time, the optimal design's verdict (``verified``, the failure), its
rest angle against the request (the sign), and every design's residual on the scene and on the high-fidelity scene.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from model.scene import preset_names

NEGATIVE = ("em-Ke0.2", ["--angle-deg", "-45", "--time", "2.2", "--vmax", "24", "--imax", "10"])


def run(scene: str, extra: list[str], curve_points: int) -> dict:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "ocp.cli", "slew", scene, *extra, "--out", out,
                               "--insensitivity-points", str(curve_points)], capture_output=True, text=True)
        row = {"scene": scene, "args": extra, "exit": proc.returncode, "wall_s": time.perf_counter() - start,
               "error": [ln for ln in proc.stderr.splitlines() if ln.startswith("flexarm: error")]}
        summary_path = Path(out) / "summary.json"
        if summary_path.exists():
            s = json.loads(summary_path.read_text())
            opt = s["optimal"]
            theta_T = math.radians(s["angle_deg"])
            row.update(verified=opt["verified"], failure=opt.get("verdict_failure", ""), theta_T=theta_T,
                       theta_rest=opt["model"]["theta_rest"], K=opt["K"], degree=opt["degree"],
                       mesh_resolved=opt["mesh_resolved"],
                       residual={n: [s[n]["residual_amplitude"], s[n]["high_fidelity_residual_amplitude"]]
                                 for n in s if isinstance(s[n], dict) and "residual_amplitude" in s[n]},
                       within_limits={n: s[n]["within_limits"] for n in s
                                      if isinstance(s[n], dict) and "within_limits" in s[n]})
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--presets", default=",".join(preset_names()))
    ap.add_argument("--insensitivity-points", type=int, default=0)
    args = ap.parse_args()
    rows = []
    for scene, extra in [NEGATIVE] + [(p, []) for p in args.presets.split(",")]:
        rows.append(run(scene, extra, args.insensitivity_points))
        print(json.dumps(rows[-1]), flush=True)
        if args.json:
            args.json.write_text(json.dumps({"date": time.strftime("%Y-%m-%d"), "runs": rows}, indent=1))


if __name__ == "__main__":
    main()
