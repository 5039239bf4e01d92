"""Bad input, fuzzed (issue 6): mutated scene files fed to ``flexarm show`` and ``flexarm simulate``.

At least 200 scene files are generated deterministically (seeded) from the presets: missing tables and keys,
wrong types (strings, lists, inline tables, booleans where numbers go and the reverse), NaN, inf, -inf, negative
and zero values, unknown keys and tables, huge (1e15, 1e300, a 400-digit integer, 1e400 which TOML reads as inf)
and tiny (1e-300) numbers, malformed TOML and files that are not text, plus seeded random combinations of two or
three mutations. Every one of them must either run (exit 0) or exit non-zero with exactly one non-empty stderr
line ``flexarm: error: ...`` that names the mutated field (a dotted ``table.key``, the table, or ``scene`` for a
file that is not a scene file) -- never a traceback, never a hang.

* In the default run ALL cases go through the command line's ``ocp.cli.main(argv)`` in-process (an exception
  escaping ``main`` fails the test: that is the traceback case), and a representative ~40 subprocess runs
  (20 cases x show/simulate) go through the real ``flexarm`` executable with a timeout.
* ``-m exhaustive`` runs the full subprocess sweep (every case, both commands: 400+ interpreter start-ups, several
  minutes), kept out of the default run (and CI) because the in-process sweep already covers every case.

``simulate`` runs with ``--t-end 0.01`` and the built-in default input (the rigid design of 45 deg in 4 s), so
each run is short. A run that exits 0 must also produce finite numbers: ``show --json`` without NaN/inf and a
``simulate`` summary with ``success`` true.
"""
from __future__ import annotations

import concurrent.futures
import json
import math
import random
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import pytest

from model.scene import preset_names
from ocp.cli import main

SEED = 20261212
SUBPROCESS_TIMEOUT_S = 60.0
T_END = "0.01"

# ----------------------------------------------------------------------------- the field catalogue

NUMBER_FIELDS = ("arm.length", "arm.rho", "arm.EI", "hub.radius", "hub.mass", "hub.extra_inertia", "root.K_e",
                 "root.attachment_deg", "payload.mass", "payload.inertia", "motor.R_a", "motor.L_a", "motor.K_m",
                 "motor.K_b", "motor.B", "motor.gear_ratio", "motor.efficiency", "model.damping", "limits.vmax",
                 "limits.imax", "model.tolerance")
BOOL_FIELDS = ("model.coupling", "model.inductance", "model.rigid", "model.linearized")
STRING_FIELDS = ("drive.kind", "model.shortening", "model.fidelity")
INT_FIELDS = ("model.modes",)
TABLES = ("arm", "hub", "root", "payload", "motor", "drive", "model", "limits")

# TOML literals (written verbatim after "key = "). Every number field gets the CORE values and two of the EXTRA
# ones (taken in turn, so each extra value hits several fields); the other types get all of theirs.
CORE_NUMBERS = ("nan", "inf", "-1.0", "0", "1e300", "1e-300")
EXTRA_NUMBERS = ('"abc"', "-inf", "[1.0, 2.0]", "{ x = 1.0 }", "true", '"1.0"', "0.0", "-1e300", "1e400", "1e15",
                 "-1e-300", "false", "1" + "0" * 400)
BAD_NUMBERS = CORE_NUMBERS + EXTRA_NUMBERS
BAD_BOOLS = ('"true"', "1", "nan", "[true]", "{ x = true }")
BAD_STRINGS = ("3", "true", '"bogus"', '""', '["voltage"]', "{ x = 1 }", '"VOLTAGE"')
BAD_INTS = ("0", "-1", "9", "2.0", '"3"', "true", "nan", "[3]", "1e300", "1" + "0" * 30)


def _values(dotted: str) -> tuple[str, ...]:
    if dotted in NUMBER_FIELDS:
        i = NUMBER_FIELDS.index(dotted)
        return CORE_NUMBERS + (EXTRA_NUMBERS[(2 * i) % len(EXTRA_NUMBERS)],
                               EXTRA_NUMBERS[(2 * i + 1) % len(EXTRA_NUMBERS)])
    return {**dict.fromkeys(BOOL_FIELDS, BAD_BOOLS), **dict.fromkeys(STRING_FIELDS, BAD_STRINGS),
            **dict.fromkeys(INT_FIELDS, BAD_INTS)}[dotted]


VALID_ALTERNATIVES = {   # in-range values that must run (or name the field they make inconsistent)
    "drive.kind": ('"torque"', '"angle"', '"voltage"'), "model.shortening": ('"none"', '"exact"'),
    "model.fidelity": ('"auto"', '"fixed"'),
    "model.modes": ("1", "8"), "model.rigid": ("true",), "model.inductance": ("false",),
    "model.linearized": ("true",), "model.coupling": ("false",), "root.K_e": ('"inf"', "1e-3", "1e8"),
    "root.attachment_deg": ("90.0", "-180.0", "180.0", "180.5"), "model.damping": ("0.999", "1.0"),
    "motor.efficiency": ("1.0000001",),
}
# the edges of the documented physical ranges (model/scene.py): inside must run, outside must name the field
RANGE_EDGES = {
    "arm.length": (("1e-3", "1e3"), ("9.9e-4", "1.01e3")), "hub.radius": (("1e3",), ("1.01e3",)),
    "root.K_e": (("1e-6", "1e15"), ("9.9e-7", "1e-12")), "motor.K_m": (("1e3", "1e-12"), ("1.01e3", "9e-13")),
    "motor.K_b": (("1e3", "1e-12"), ("1.01e3", "9e-13")), "motor.L_a": (("1e-12",), ("9e-13",)),
    "arm.EI": (("1e-12", "1e15"), ("9e-13", "1.01e15")), "arm.rho": (("1e-12",), ("9e-13",)),
    "payload.mass": (("1.35",), ("1e6",)), "payload.inertia": (("1.35",), ("1e6",)),
}

# A mutation that makes another field inconsistent may name that other field instead (it is still the field the
# user has to fix). Keys: (mutated field, literal); values: the fields that may be named.
_VOLTAGE_KEYS = ("motor.R_a", "motor.L_a", "motor.K_m", "motor.K_b")
CROSS_FIELD = {
    ("drive.kind", '"voltage"'): _VOLTAGE_KEYS,             # a torque preset has no motor circuit
    ("model.rigid", "true"): ("drive.kind",),
    ("model.linearized", "true"): ("model.shortening",),
    ("model.shortening", '"quartic"'): ("model.linearized",),
    ("model.inductance", "true"): ("motor.L_a",),
}


@dataclass(frozen=True)
class Case:
    """One mutated scene file: ``text`` (str, or bytes for a file that is not UTF-8), the fields any error must
    name (one of them suffices; empty: the case must run), and whether it may run at all."""

    ident: str
    text: str | bytes
    fields: tuple[str, ...]
    must_fail: bool = False


def _preset_data(name: str) -> dict:
    return tomllib.loads(resources.files("model.presets").joinpath(f"{name}.toml").read_text())


def _literal(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(value)


def _render(data: dict[str, dict[str, str]]) -> str:
    """TOML text from {table: {key: literal}} (literals verbatim)."""
    out = []
    for table, keys in data.items():
        out.append(f"[{table}]")
        out += [f"{k} = {v}" for k, v in keys.items()]
        out.append("")
    return "\n".join(out)


def _literals(name: str) -> dict[str, dict[str, str]]:
    return {t: {k: _literal(v) for k, v in keys.items()} for t, keys in _preset_data(name).items()}


def _set(data, dotted: str, literal: str | None):
    table, key = dotted.split(".")
    if literal is None:
        data.get(table, {}).pop(key, None)
    else:
        data.setdefault(table, {})[key] = literal


def _must_fail(dotted: str, literal: str) -> bool:
    """Values no field accepts: wrong types, NaN, -inf, |x| > 1e15 (inf is a valid root.K_e only)."""
    if dotted in BOOL_FIELDS:
        return literal not in ("true", "false")
    if dotted in STRING_FIELDS:
        return literal not in VALID_ALTERNATIVES.get(dotted, ())
    if dotted in INT_FIELDS:
        return literal in BAD_INTS
    if dotted in RANGE_EDGES:
        inside, outside = RANGE_EDGES[dotted]
        if literal in inside + outside:
            return literal in outside
    if dotted == "root.K_e" and literal == '"inf"':
        return False
    wrong = literal.startswith(('"', "[", "{")) or literal in ("true", "false", "nan", "-inf", "-1e300", "1e300")
    huge = literal.startswith("1" + "0" * 30)
    inf = literal in ("inf", "1e400") and dotted != "root.K_e"
    return wrong or huge or inf


def generate_cases() -> list[Case]:
    rng = random.Random(SEED)
    presets = preset_names()
    cases: list[Case] = []
    k = 0

    def base() -> tuple[str, dict]:
        nonlocal k
        name = presets[k % len(presets)]
        k += 1
        return name, _literals(name)

    # field-level mutations: every field x bad values of its type, on presets taken in turn
    for group in (NUMBER_FIELDS, BOOL_FIELDS, STRING_FIELDS, INT_FIELDS):
        for dotted in group:
            edges = sum(RANGE_EDGES.get(dotted, ((), ())), ())
            for literal in _values(dotted) + VALID_ALTERNATIVES.get(dotted, ()) + edges:
                name, data = base()
                _set(data, dotted, literal)
                fields = (dotted,) + CROSS_FIELD.get((dotted, literal), ())
                cases.append(Case(f"{name}:{dotted}={literal[:12]}", _render(data), fields,
                                  _must_fail(dotted, literal)))
    # missing keys (required ones must be named; optional ones run) and missing tables
    for dotted in NUMBER_FIELDS + BOOL_FIELDS + STRING_FIELDS + INT_FIELDS:
        name, data = base()
        table, key = dotted.split(".")
        if key not in data.get(table, {}):
            name, data = "em-cantilever", _literals("em-cantilever")
            if key not in data.get(table, {}):
                continue
        _set(data, dotted, None)
        cases.append(Case(f"{name}:{dotted}-missing", _render(data), (dotted,),
                          dotted in ("arm.length", "arm.rho", "arm.EI", "drive.kind") + _VOLTAGE_KEYS))
    for table in TABLES:
        for name in ("em-Ke0.2", "jsv-3m"):
            data = _literals(name)
            if table in data:
                del data[table]
                cases.append(Case(f"{name}:[{table}]-missing", _render(data), (table,),
                                  table in ("arm", "drive") or (table == "motor" and name == "em-Ke0.2")))
    # unknown keys and tables, tables that are not tables
    for table in TABLES:
        name, data = base()
        data.setdefault(table, {})["colour"] = '"red"'
        cases.append(Case(f"{name}:{table}.colour-unknown", _render(data), (f"{table}.colour",), True))
    for extra in ("gearbox", "Arm", "arm2", "sensor"):
        name, data = base()
        data[extra] = {"ratio": "3"}
        cases.append(Case(f"{name}:[{extra}]-unknown", _render(data), (extra,), True))
    for j, table in enumerate(TABLES):
        name, data = base()
        body = _render({t: v for t, v in data.items() if t != table})
        if j % 2:   # a top-level key after a table header would land inside that table: write it first
            cases.append(Case(f"{name}:{table}=3.0-not-a-table", f"{table} = 3.0\n" + body, (table,), True))
        else:
            cases.append(Case(f"{name}:[[{table}]]-array", body + f"\n[[{table}]]\nx = 1\n", (table,), True))
    name, data = base()
    cases.append(Case(f"{name}:[arm.extra]-subtable", _render(data) + "\n[arm.extra]\nx = 1\n", ("arm.extra",), True))
    # malformed files
    good = _render(_literals("em-cantilever"))
    malformed = {
        "truncated": good[: len(good) // 2] + "[mo",
        "unclosed-table": "[arm\nlength = 1.0\n",
        "double-equals": "[arm]\nlength = = 1.0\n",
        "duplicate-key": good.replace("EI = 75.0", "EI = 75.0\nEI = 76.0"),
        "duplicate-table": good + "\n[arm]\nlength = 2.0\n",
        "unterminated-string": good.replace('kind = "voltage"', 'kind = "voltage'),
        "bare-word": good.replace("EI = 75.0", "EI = seventy"),
        "bad-number": good.replace("EI = 75.0", "EI = 7.5.0"),
        "python-syntax": "arm = {'length': 1.0}\n",
        "json": json.dumps(_preset_data("em-cantilever")),
        "yaml": "arm:\n  length: 1.0\n",
        "nul-bytes": good.replace("[hub]", "[hub]\x00"),
    }
    for ident, text in malformed.items():
        cases.append(Case(f"malformed:{ident}", text, ("scene",), True))
    cases.append(Case("malformed:not-utf8", good.encode() + b"\n# \xff\xfe\xfa\n", ("scene",), True))
    cases.append(Case("malformed:binary", bytes(range(256)) * 4, ("scene",), True))
    cases.append(Case("empty-file", "", ("arm",), True))
    cases.append(Case("only-comments", "# nothing here\n", ("arm",), True))
    # seeded random combinations of two or three field mutations
    pool = ([(d, v) for d in NUMBER_FIELDS for v in BAD_NUMBERS] + [(d, v) for d in BOOL_FIELDS for v in BAD_BOOLS]
            + [(d, v) for d in STRING_FIELDS for v in BAD_STRINGS] + [(d, v) for d in INT_FIELDS for v in BAD_INTS])
    for j in range(30):
        name = rng.choice(presets)
        data = _literals(name)
        chosen = rng.sample(pool, rng.choice((2, 3)))
        fields: tuple[str, ...] = ()
        for dotted, literal in chosen:
            _set(data, dotted, literal)
            fields += (dotted,) + CROSS_FIELD.get((dotted, literal), ())
        must = any(_must_fail(d, v) for d, v in chosen)
        cases.append(Case(f"random{j:02d}:{name}:" + ",".join(f"{d}={v[:8]}" for d, v in chosen),
                          _render(data), fields, must))
    return cases


CASES = generate_cases()
IDS = [c.ident for c in CASES]
# 20 representative cases for the default subprocess run: one of each category, then spread over the list
_CATEGORIES = (":model.modes=8", ":arm.length=1e-3$", ":root.K_e=1e-3$", ":arm.EI=nan", "=-inf", ":arm.rho=1e300",
               "=1e-300", "=1" + "0" * 11, ":root.K_e=9.9e-7", ":payload.mass=1e6",
               ":drive.kind=\"angle\"", "-missing", "[motor]-missing", "[gearbox]-unknown", "[[arm]]-array",
               "malformed:truncated", "malformed:not-utf8", "malformed:binary", "empty-file", "random0")


def _sample(cases: list[Case], n: int = 20) -> list[Case]:
    chosen = []
    for pattern in _CATEGORIES:    # "...$": the case name ends so
        hit = next((c for c in cases if c not in chosen and (c.ident.endswith(pattern[:-1]) if pattern.endswith("$")
                                                              else pattern in c.ident)), None)
        if hit is not None:
            chosen.append(hit)
    for c in cases[:: max(1, len(cases) // n)]:
        if len(chosen) >= n:
            break
        if c not in chosen:
            chosen.append(c)
    return chosen[:n]


SUBPROCESS_SAMPLE = _sample(CASES)


def _write(case: Case, folder: Path) -> Path:
    path = folder / "scene.toml"
    if isinstance(case.text, bytes):
        path.write_bytes(case.text)
    else:
        path.write_text(case.text)
    return path


def check_outcome(case: Case, command: str, code: int, stdout: str, stderr: str, out: Path | None = None):
    """The acceptance rule of the fuzz test for one run of one command (code None: it timed out)."""
    assert code is not None, f"{case.ident}: flexarm {command} hung for more than {SUBPROCESS_TIMEOUT_S:g} s"
    assert "Traceback" not in stderr and "Traceback" not in stdout, stderr
    if code == 0:
        assert not case.must_fail, f"{case.ident}: {command} accepted a scene it must refuse"
        if command == "show":
            info = json.loads(stdout)
            text = json.dumps(info)
            assert "NaN" not in text and "Infinity" not in text.replace('"inf"', ""), \
                f"{case.ident}: show printed non-finite figures"
        else:
            summary = json.loads((out / "summary.json").read_text())
            assert summary["success"] is True, summary["message"]
        return
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"{case.ident}: {command} exit {code} with stderr {stderr!r} (stdout {stdout[-300:]!r})"
    assert lines[0].startswith("flexarm: error: "), lines[0]
    assert code == 2, f"{case.ident}: exit {code}"
    if case.fields:
        assert any(f in lines[0] for f in case.fields), f"{case.ident}: {lines[0]!r} names none of {case.fields}"


def test_there_are_at_least_200_distinct_cases():
    assert len(CASES) >= 200
    assert len(set(IDS)) == len(IDS)
    assert len({c.text for c in CASES}) == len(CASES)
    assert sum(c.must_fail for c in CASES) >= 150


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_fuzzed_scene_in_process(case, tmp_path, capsys):
    path = _write(case, tmp_path)
    for command, argv in (("show", ["show", str(path), "--json"]),
                          ("simulate", ["simulate", str(path), "--t-end", T_END, "--out", str(tmp_path / "out")])):
        code = main(argv)       # an exception escaping main() fails the test: the traceback case
        captured = capsys.readouterr()
        check_outcome(case, command, code, captured.out, captured.err, tmp_path / "out")


# ----------------------------------------------------------------------------- through the real executable

def _flexarm() -> list[str]:
    exe = shutil.which("flexarm")
    return [exe] if exe else [sys.executable, "-m", "ocp.cli"]


def _run_subprocess(case: Case, folder: Path) -> list[tuple[str, int, str, str, Path]]:
    folder.mkdir(parents=True, exist_ok=True)
    path = _write(case, folder)
    runs = []
    for command, args in (("show", ["show", str(path), "--json"]),
                          ("simulate", ["simulate", str(path), "--t-end", T_END, "--out", str(folder / "out")])):
        try:
            res = subprocess.run(_flexarm() + args, capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S,
                                 errors="replace")
        except subprocess.TimeoutExpired:      # reported by the test of this case (not from a worker thread)
            runs.append((command, None, "", "", folder / "out"))
            continue
        runs.append((command, res.returncode, res.stdout, res.stderr, folder / "out"))
    return runs


def _sweep(cases: list[Case], folder: Path) -> dict[str, list]:
    with concurrent.futures.ThreadPoolExecutor(max_workers=3) as pool:
        futures = {c.ident: pool.submit(_run_subprocess, c, folder / f"case{i:03d}") for i, c in enumerate(cases)}
        return {ident: f.result() for ident, f in futures.items()}


@pytest.fixture(scope="module")
def sample_runs(tmp_path_factory):
    return _sweep(SUBPROCESS_SAMPLE, tmp_path_factory.mktemp("fuzz-sample"))


@pytest.fixture(scope="module")
def all_runs(tmp_path_factory):
    return _sweep(CASES, tmp_path_factory.mktemp("fuzz-all"))


@pytest.mark.parametrize("case", SUBPROCESS_SAMPLE, ids=[c.ident for c in SUBPROCESS_SAMPLE])
def test_fuzzed_scene_subprocess_sample(case, sample_runs):
    for command, code, out, err, folder in sample_runs[case.ident]:
        check_outcome(case, command, code, out, err, folder)


@pytest.mark.exhaustive
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_fuzzed_scene_subprocess_all(case, all_runs):
    for command, code, out, err, folder in all_runs[case.ident]:
        check_outcome(case, command, code, out, err, folder)
