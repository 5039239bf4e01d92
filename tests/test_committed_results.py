"""The committed studies (docs/studies/<name>/) are the current code's results: their study.json records the
flexarm version and defaults of this code (``ocp.study_results.code_fingerprint``), their definition is their study
file's, and their results.csv has this code's columns and one row for each of the study's cases (a case id hashes
the case's scene values, so a changed preset shows too). Reads files only: fast."""

import csv
import importlib.util
import json
import tomllib
from pathlib import Path

import pytest

from ocp import study as st
from ocp.study_results import code_fingerprint, read_results

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("regenerate_studies", ROOT / "scripts" / "regenerate_studies.py")
regenerate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(regenerate)


MISSING = object()


def differences(made, now, prefix="") -> list[str]:
    """The dotted keys whose values differ between two JSON trees (MISSING: a key one of them lacks)."""
    if isinstance(made, dict) and isinstance(now, dict):
        return [d for k in sorted(set(made) | set(now))
                for d in differences(made.get(k, MISSING), now.get(k, MISSING), f"{prefix}{k}.")]
    if made is MISSING:
        return [f"{prefix.rstrip('.')}: not recorded"]
    return [] if made == now else [f"{prefix.rstrip('.')}: {made!r} -> {now!r}"]


def test_there_are_committed_studies():
    assert regenerate.committed(), "no docs/studies/*/study.json: nothing is checked"


@pytest.mark.parametrize("name", regenerate.committed())
def test_a_committed_study_was_made_by_the_current_code(name):
    folder, source = regenerate.DOCS / name, regenerate.study_file(name)
    hint = f"regenerate with: {regenerate.command(name)}"
    record = json.loads((folder / "study.json").read_text())
    made, now = record.get("code", {}), code_fingerprint()
    changed = differences({k: made[k] for k in ("flexarm_version", "defaults") if k in made},
                          {k: now[k] for k in ("flexarm_version", "defaults")})
    assert not changed, f"{folder} was made by other code ({'; '.join(changed)[:1500]}); {hint}"
    assert source.exists(), f"{folder}: no study file {source}"
    data = tomllib.loads(source.read_text())
    assert record["source"] == data, f"{source} changed after {folder} was made; {hint}"
    study = st.parse_study(data, name=name, root=source.parent)
    with open(folder / "results.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header == study.columns(), f"{folder}/results.csv has other columns than the code's; {hint}"
    ids = {r["case_id"] for r in read_results(folder / "results.csv")}
    assert ids == {c.case_id for c in study.cases()}, f"{folder}/results.csv has other cases than the study's; {hint}"
