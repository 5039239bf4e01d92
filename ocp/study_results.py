"""The files of a study's results (``ocp.study``): ``results.csv``, one row a case, its cells written by
``csv_value``; and the code fingerprint that ``study.json`` records, so that a rerun never mixes results of other
code into a folder (``check_same_code``)."""

from __future__ import annotations

import csv
import hashlib
import inspect
import json
import math
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import casadi
import numpy as np
import scipy

from model.errors import InputError
from ocp import collocation, slew
from ocp.study import SIMULATE_DEFAULTS


def csv_value(v) -> str:
    """A value as a results.csv cell: "" for None, 1/0 for a boolean, floats to 10 significant digits."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return "inf" if v == math.inf else f"{v:.10g}"
    if isinstance(v, (np.floating, np.integer)):
        return csv_value(v.item())
    return str(v)


class ResultsFile:
    """``results.csv``: the header, then one row a case, appended and flushed as cases finish."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), list(columns)
        self.previous: dict[str, dict] = {}
        if self.path.exists() and self.path.stat().st_size > 0:
            text = self.path.read_text()
            if not text.endswith("\n"):            # a row cut by an interruption: drop it
                text = text[: text.rfind("\n") + 1]
                self.path.write_text(text)
            rows = list(csv.reader(text.splitlines()))
            if rows and rows[0] != self.columns:
                raise InputError(f"{self.path}: holds results of a different study (its columns differ); "
                                 "use another --out DIR")
            for r in rows[1:]:
                if len(r) == len(self.columns):
                    rec = dict(zip(self.columns, r))
                    self.previous[rec["case_id"]] = rec
            self._fh = open(self.path, "a", newline="")
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "w", newline="")
            csv.writer(self._fh).writerow(self.columns)
            self._fh.flush()
        self._writer = csv.writer(self._fh)

    def append(self, row: dict) -> None:
        self._writer.writerow([row.get(c, "") for c in self.columns])
        self._fh.flush()
        self.previous[row["case_id"]] = {c: row.get(c, "") for c in self.columns}

    def close(self) -> None:
        self._fh.close()


def read_results(path: str | Path) -> list[dict]:
    """The rows of a results.csv (the last row of a case id wins), in case-index order."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    latest = {r["case_id"]: r for r in rows}
    return sorted(latest.values(), key=lambda r: int(r["index"]))


def code_fingerprint() -> dict:
    """The code behind a study's results, recorded in study.json as "code": ``flexarm_version``; ``defaults``:
    the default arguments of ``ocp.slew.optimal_slew``, its objective weights and mesh refinement tolerance,
    Ipopt's options (``ocp.collocation.IPOPT_OPTIONS``) and SIMULATE_DEFAULTS, as JSON values; ``digest``: a hash
    of both. ``libraries``: the Python, CasADi, NumPy and SciPy versions, for information only (not in the digest:
    upgrading them changes no default of flexarm). tests/test_committed_results.py checks docs/studies with it."""
    try:
        flexarm_version = version("flexarm")
    except PackageNotFoundError:     # a source tree that was not installed
        flexarm_version = "not installed"
    params = inspect.signature(slew.optimal_slew).parameters
    defaults = {"optimal_slew": {n: p.default for n, p in params.items() if p.default is not p.empty},
                "optimal_weights": slew.DEFAULT_WEIGHTS, "refine_tol": slew.REFINE_TOL,
                "ipopt_options": collocation.IPOPT_OPTIONS, "simulate": SIMULATE_DEFAULTS}
    defaults = json.loads(json.dumps(defaults, sort_keys=True))       # JSON values: what study.json holds
    key = json.dumps({"flexarm_version": flexarm_version, "defaults": defaults}, sort_keys=True)
    return {"flexarm_version": flexarm_version, "defaults": defaults,
            "digest": hashlib.sha256(key.encode()).hexdigest()[:16],
            "libraries": {"python": platform.python_version(), "casadi": casadi.__version__,
                          "numpy": np.__version__, "scipy": scipy.__version__}}


def check_same_code(out: Path, code: dict) -> None:
    """InputError if ``out`` holds results (a results.csv with rows) made by other code than ``code``."""
    results = out / "results.csv"
    if not results.exists() or results.read_text().count("\n") < 2:
        return
    try:
        made = json.loads((out / "study.json").read_text()).get("code", {})
    except (OSError, ValueError, AttributeError):
        made = {}
    if made.get("digest") != code["digest"]:
        raise InputError(f"{results}: made by other code (flexarm {made.get('flexarm_version', '?')}, defaults "
                         f"{made.get('digest', 'not recorded')}; now {code['flexarm_version']}, {code['digest']}): "
                         "use another --out DIR, or delete that results.csv to rerun every case")
