"""Regenerate the committed studies (docs/studies/<name>/) with the current code, from scratch.

Each study's results.csv, study.json and figures/ are deleted, then the study is run again from its study file
(scripts/example_studies/<name>.toml) by scripts/example_studies/run_examples.py, which also refreshes its entry
of docs/studies/summary.json. tests/test_committed_results.py names this command when a committed study was made
by other code (``ocp.study_results.code_fingerprint``).

    python scripts/regenerate_studies.py [--only NAME] [--workers N | --dask ADDRESS|local:N]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
DOCS = HERE.parent / "docs" / "studies"
RUN_EXAMPLES = HERE / "example_studies" / "run_examples.py"


def study_file(name: str) -> Path:
    """The study file a committed study ``docs/studies/<name>/`` is made from."""
    return HERE / "example_studies" / f"{name}.toml"


def committed() -> list[str]:
    """The names of the committed studies (the folders of docs/studies/ with a study.json)."""
    return sorted(p.parent.name for p in DOCS.glob("*/study.json"))


def command(name: str) -> str:
    """The command that regenerates one committed study."""
    return f"python scripts/regenerate_studies.py --only {name} --workers 2"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=committed(), default=None, help="one study (default: every committed one)")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--workers", type=int, default=None, help="local worker processes")
    group.add_argument("--dask", default=None, help='a Dask scheduler address or "local:N"')
    args = ap.parse_args()
    executor = ["--workers", str(args.workers)] if args.workers else ["--dask", args.dask] if args.dask else []
    for name in [args.only] if args.only else committed():
        folder = DOCS / name
        for stale in ("results.csv", "study.json"):
            (folder / stale).unlink(missing_ok=True)
        shutil.rmtree(folder / "figures", ignore_errors=True)
        print(f"regenerating {folder} from {study_file(name)}", flush=True)
        subprocess.run([sys.executable, str(RUN_EXAMPLES), "--only", name, *executor], check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
