"""Bad command-line values, fuzzed (issue 11): mutated command lines of ``flexarm slew``, ``design``, ``simulate``
and ``study``, both directions.

* Every invalid value (negative, zero, NaN, inf, huge, tiny, non-numeric, empty, out of range, unknown options and
  choices, abbreviations, missing values, bad ``--robust`` bands, paths that are files or missing, a limit that has
  no meaning for the scene's drive, options that contradict each other) must end in exactly one stderr line
  ``flexarm: error: <option> = <value>: <reason>`` naming the mutated option, with exit status 2, before the command
  runs.
* Every valid in-range value (the ends of each documented range included) must NOT be refused: the command is
  reached, with the value as typed.

The command bodies (``_cmd_slew``, ``_cmd_design``, ``_cmd_simulate``, ``_cmd_study``) are replaced by stubs
that record their arguments: the point is the validation, which ``ocp.cli.main`` runs before the body, not the
slews. Cases: one mutation at a time of every option of a valid base command line (each catalogue value), the
scene-dependent cases (torque and angle drives, clamped roots, trapezoidal profiles), and seeded random combinations
of two or three mutations of the options that do not constrain each other. ``-m exhaustive`` runs many more random
combinations, and every issue case through the real executable.
"""
from __future__ import annotations

import contextlib
import io
import math
import random
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

import ocp.cli as cli
from model.scene import load_scene, scene_to_toml
from ocp.robust import parse_robust

SEED = 20261218
ONE_LINE = re.compile(r"flexarm: error: (?P<option>\S+) = (?P<value>.*?): (?P<reason>\S.*)")
ROOT = Path(__file__).resolve().parents[1]

NONFINITE = ("nan", "-nan", "NaN", "inf", "-inf", "Infinity", "1e400", "-1e400")
NOT_NUMBERS = ("abc", "", " ", "1,5", "0x10", "1..2", "1e", "ten", "--", "-x", "4 s")
NOT_INTEGERS = NOT_NUMBERS + ("2.5", "1e3", "20.0", "nan", "inf")

# option -> (invalid values, valid values); the base command lines below are valid on their own
SLEW_REQUEST = {
    "--angle-deg": (NONFINITE + NOT_NUMBERS + ("0", "-0", "0.0", "1e-4", "-9e-4", "3600.5", "-3601", "1e300", "-1e6"),
                    ("45", "-45", "1e-3", "-1e-3", "3600", "-3600", "90.5", "-1e1", "360")),
    "--time": (NONFINITE + NOT_NUMBERS + ("-1", "0", "-0", "1e-4", "-1e-3", "500.001", "1e300", "1e15"),
               ("1e-3", "0.5", "2.2", "4", "500", "3e0")),
    "--vmax": (NONFINITE + NOT_NUMBERS + ("-3", "0", "-0", "1e-13", "1.1e15", "1e300", "-1e3"),
               ("1e-12", "24", "10", "1e15", "2.5e1")),
    "--imax": (NONFINITE + NOT_NUMBERS[:5] + ("-3", "0", "1e-13", "1e16", "-1e-3"), ("1e-12", "10", "0.5", "1e15")),
}
TOLERANCES = {
    "--rtol": (NONFINITE[:4] + NOT_NUMBERS[:4] + ("0", "-1e-8", "1", "2", "1e-16", "1e300"),
               ("1e-15", "1e-8", "0.5", "0.999")),
    "--atol": (NONFINITE[:4] + NOT_NUMBERS[:4] + ("0", "-1", "1", "1e-21", "1e-300"), ("1e-20", "1e-10", "0.5")),
}
OUT = ("--out", ("", "{file}", "{file}/sub", "{dir}/a\0b", "x" * 5000), ("{tmp}/new", "{dir}", "{tmp}/a/b/c"))
SLEW = {
    **SLEW_REQUEST,
    "--K": (NOT_INTEGERS + ("0", "-5", "1", "19", "4001", "10" + "0" * 30, "-1e3"), ("20", "60", "400", "4000")),
    "--degree": (NOT_INTEGERS[:6] + ("0", "6", "9", "-1", "3.0"), ("1", "2", "3", "4", "5")),
    "--scheme": (("gauss", "", "LEGENDRE", "radau2"), ("legendre", "radau")),
    "--hold": (("cubic", "ZOH", ""), ("linear", "zoh")),
    "--solver": (("snopt", "", "Ipopt", "AUTO"), ("auto", "fatrop", "ipopt")),
    "--compile": (("maybe", "", "true"), ("auto", "yes", "no")),
    "--robust": (("foo=0.1", "arm.E=0.1", "drive.kind=0.1", "EI=abc", "EI=nan", "EI=inf", "EI=0", "EI=1", "EI=-0.2",
                  "EI=1.2:0.8", "EI=0:1", "EI=0.5:1e30", "", "EI", "=0.1", "EI=", "EI=0.1,,rho=0.1",
                  "EI=0.1,arm.EI=0.1", "arm.length=0.1", "payload.mass=-1", "payload.mass=1e9", "K_e=1e-6:1",
                  "model.modes=0.1", "limits.vmax=0.1", "EI=0.1;rho=0.1"),
                 ("EI=0.1", "EI=0.64:1.44", "arm.EI=0.2,payload.mass=0.1", "K_e=0.3", "root.K_e=0.7:1.3",
                  "R_a=0.1,K_m=0.05", "rho=0.9:1.1", "hub.mass=0.2", "payload.inertia=1e-3", "L_a=0.5", "B=0.5",
                  "K_b=0.01", "hub.extra_inertia=0.01", "EI=0.999", "EI=1e-9:1e3", "EI=0.2,payload.mass=0:0.1")),
}
DESIGN = {
    **SLEW_REQUEST, **TOLERANCES,
    "--profile": (("sine", "", "Cycloidal", "trapezoidal"), ("cycloidal", "poly345", "poly4567")),
    "--accel-fraction": (NONFINITE[:4] + NOT_NUMBERS[:4] + ("0.25", "0.5"), ()),   # the base profile is cycloidal
    "--dt": (NONFINITE[:4] + NOT_NUMBERS[:4] + ("0", "-1e-3", "4.001", "5", "3.9e-6", "1e-300"),
             ("1e-3", "4", "4e-6", "0.01")),
}
SIMULATE = {
    **TOLERANCES,
    "--t-end": (NONFINITE[:5] + NOT_NUMBERS[:5] + ("0", "-1", "1e-4", "1000.5", "1e300"),
                ("1e-3", "0.01", "8", "1000")),
    "--input": (("{missing}", "{dir}", "", "{csv_header}", "{csv_text}", "{csv_empty}", "{csv_back}", "{csv_nan}"),
                ("{csv}",)),
    "--method": (("rk4", "", "CVODES"), ("cvodes", "adams", "idas")),
    "--hold": (("zoh", "cubic"), ("linear",)),               # zoh without --input: nothing to hold
}
STUDY = {
    "--workers": (NOT_INTEGERS[:7] + ("0", "-1", "257", "10" * 10), ("1", "2", "256")),
    "--max-cases": (NOT_INTEGERS[:7] + ("0", "-3"), ("1", "7", "1000000")),
    "--dask": (("", "local:", "local:0", "local:-1", "local:x", "local:257", "local:2.5", "tcp://", "tcp://host:0",
                "tcp://host:70000", "http://host:8786", "host name:8786", "::", "tcp://-host", "tcp://host:",
                "inproc://x/1"),
               ("local:1", "local:2", "local:256", "tcp://127.0.0.1:8786", "localhost:8786", "scheduler",
                "tls://sched.example.org:8786", "tcp://[::1]:8786", "ucx://10.0.0.2:13337")),
}
for table in (SLEW, DESIGN, SIMULATE, STUDY):
    table["--out"] = OUT[1:]

BASES = {"slew": ("slew", "em-Ke0.2", "--out", "{tmp}/out"), "design": ("design", "em-Ke0.2", "--out", "{tmp}/out"),
         "simulate": ("simulate", "em-Ke0.2", "--out", "{tmp}/out"),
         "study": ("study", "{study}", "--out", "{tmp}/out")}
TABLES = {"slew": SLEW, "design": DESIGN, "simulate": SIMULATE, "study": STUDY}
DEPENDENT = {"--dt", "--accel-fraction", "--input", "--dask"}   # left out of the random combinations

# (argv without --out, the option the error names or None: accepted)
SCENE_CASES = [
    (("slew", "jsv-1m", "--imax", "10"), "--imax"), (("design", "jsv-1m", "--imax", "1e-3"), "--imax"),
    (("slew", "jsv-1m", "--vmax", "5"), None), (("design", "jsv-1m", "--vmax", "5"), None),
    (("slew", "jsv-1m", "--robust", "R_a=0.1"), "--robust"), (("slew", "jsv-1m", "--robust", "K_m=0.1"), "--robust"),
    (("slew", "jsv-1m", "--robust", "L_a=0.1"), "--robust"),
    (("slew", "jsv-1m", "--robust", "EI=0.2,B=0.1"), None),              # B = 0 there: 0 .. 0.1 N m s/rad
    (("slew", "jsv-1m", "--robust", "EI=0.2,hub.mass=0.1,payload.mass=1"), None),
    (("slew", "em-cantilever", "--robust", "root.K_e=0.1"), "--robust"),
    (("slew", "em-cantilever", "--robust", "K_e=0.5:2"), "--robust"),
    (("slew", "em-cantilever", "--robust", "EI=0.1"), None),
    (("slew", "lab-link", "--robust", "hub.mass=0.1"), "--robust"), (("slew", "lab-link", "--robust", "B=0.1"), None),
    (("slew", "em-Ke0.2", "--residual-max", "1e-4"), "--residual-max"),
    (("slew", "em-Ke0.2", "--minimum-time", "--residual-max", "1e-4"), "--residual-max"),
    (("slew", "em-Ke0.2", "--robust", "EI=0.1", "--residual-max", "1e-4"), "--residual-max"),
    (("slew", "em-Ke0.2", "--minimum-time", "--robust", "EI=0.1", "--residual-max", "1e-4"), None),
    (("slew", "em-Ke0.2", "--minimum-time", "--robust", "EI=0.1", "--residual-max", "0"), "--residual-max"),
    (("slew", "em-Ke0.2", "--minimum-time", "--robust", "EI=0.1", "--residual-max", "nan"), "--residual-max"),
    (("slew", "em-Ke0.2", "--minimum-time", "--robust", "EI=0.1", "--residual-max", "11"), "--residual-max"),
    (("slew", "{angle_scene}"), "scene"), (("design", "{angle_scene}", "--vmax", "3"), "--vmax"),
    (("design", "{angle_scene}", "--imax", "3"), "--imax"), (("design", "{angle_scene}"), None),
    (("slew", "no-such-preset"), "scene"), (("design", "{file}"), "scene"), (("simulate", "{dir}"), "scene"),
    (("design", "em-Ke0.2", "--profile", "trapezoidal", "--accel-fraction", "0.25"), "--profile"),
    (("design", "jsv-1m", "--profile", "trapezoidal"), None),
    (("design", "jsv-1m", "--profile", "trapezoidal", "--accel-fraction", "0.5"), None),
    (("design", "jsv-1m", "--profile", "trapezoidal", "--accel-fraction", "0.01"), None),
    (("design", "jsv-1m", "--profile", "trapezoidal", "--accel-fraction", "0"), "--accel-fraction"),
    (("design", "jsv-1m", "--profile", "trapezoidal", "--accel-fraction", "0.51"), "--accel-fraction"),
    (("design", "jsv-1m", "--profile", "trapezoidal", "--accel-fraction", "nan"), "--accel-fraction"),
    (("design", "jsv-1m", "--profile", "poly345", "--accel-fraction", "0.25"), "--accel-fraction"),
    (("design", "em-Ke0.2", "--time", "0.5", "--dt", "0.6"), "--dt"),
    (("design", "em-Ke0.2", "--time", "500", "--dt", "4e-4"), "--dt"),
    (("design", "em-Ke0.2", "--time", "500", "--dt", "5e-4"), None),
    (("design", "em-Ke0.2", "--time", "1e-3", "--dt", "1e-3"), None),
    (("simulate", "em-Ke0.2", "--input", "{csv}", "--hold", "zoh"), None),
    (("simulate", "jsv-1m", "--input", "{csv}"), "--input"),          # a voltage column for a torque drive
    (("simulate", "jsv-1m", "--input", "{csv_torque}", "--t-end", "2"), None),
    (("study", "{study}", "--workers", "2", "--dask", "local:2"), "--workers"),
    (("study", "{missing}"), "study"), (("study", "{dir}"), "study"),
    (("study", "{study}", "--retry-failed=1"), "--retry-failed"), (("study", "{study}", "--quiet=yes"), "--quiet"),
    (("study", "{study}", "--retry-failed", "--no-figures", "--quiet", "--max-cases", "3"), None),
]
UNKNOWN = [("--foo", "3"), ("--foo=3",), ("--Time", "2"), ("--t", "2"), ("--angle", "30"), ("--angle_deg", "30"),
           ("-x",), ("--robus", "EI=0.1"), ("--k", "60")]


@dataclass(frozen=True)
class Case:
    argv: tuple[str, ...]
    refused_by: str | None        # the option the one-line error must name; None: the command must be reached
    ident: str


def _with(base: tuple[str, ...], *pairs: tuple[str, str]) -> tuple[str, ...]:
    out = base
    for option, value in pairs:
        out += (option, value)
    return out


def generate_cases(n_random: int = 200, seed: int = SEED) -> list[Case]:
    cases = []
    for command, table in TABLES.items():
        base = BASES[command]
        for option, (bad, good) in table.items():
            cases += [Case(_with(base, (option, v)), option, f"{command} {option} {v!r}") for v in bad]
            cases += [Case(_with(base, (option, v)), None, f"{command} {option} {v!r} ok") for v in good]
            cases.append(Case(base + (option,), option, f"{command} {option} (no value)"))
        for extra in UNKNOWN:
            cases.append(Case(base + extra, extra[0].partition("=")[0], f"{command} {' '.join(extra)}"))
        cases.append(Case(base + ("extra", "positional"), "arguments", f"{command} extra positionals"))
    cases.append(Case(("design", "em-Ke0.2"), "--out", "design without --out"))
    cases.append(Case(("study", "--out", "{tmp}/o"), "study", "study without a file"))
    cases.append(Case(("bogus",), "command", "unknown command"))
    cases.append(Case((), "command", "no command"))
    cases += [Case(argv[:2] + ("--out", "{tmp}/out") + argv[2:], who, f"scene case {i}: {' '.join(argv)}")
              for i, (argv, who) in enumerate(SCENE_CASES)]
    rng = random.Random(seed)
    for i in range(n_random):
        command = rng.choice(sorted(TABLES))
        table = {k: v for k, v in TABLES[command].items() if k not in DEPENDENT}
        options = rng.sample(sorted(table), min(len(table), rng.choice((2, 3))))
        picks = []
        for option in options:
            bad, good = table[option]
            valid = bool(good) and rng.random() < 0.5
            picks.append((option, rng.choice(good if valid else bad), valid))
        invalid = [o for o, _, valid in picks if not valid]
        argv = _with(BASES[command], *[(o, v) for o, v, _ in picks])
        cases.append(Case(argv, "|".join(invalid) or None, f"random {i}: {' '.join(map(repr, argv[4:]))}"))
    return cases


CASES = generate_cases()


@pytest.fixture(scope="module")
def paths(tmp_path_factory) -> dict[str, str]:
    tmp = tmp_path_factory.mktemp("fuzz_cli")
    (tmp / "dir").mkdir()
    files = {"file": "not a scene\n", "csv": "t,voltage\n0,0\n1,2\n2,0\n", "csv_torque": "t,torque\n0,0\n1,1\n2,0\n",
             "csv_header": "t,current\n0,1\n", "csv_text": "t,voltage\n0,abc\n", "csv_empty": "",
             "csv_back": "t,voltage\n1,0\n0,1\n", "csv_nan": "t,voltage\n0,nan\n1,0\n",
             "angle_scene.toml": scene_to_toml(load_scene("em-Ke0.2").replace("drive.kind", "angle")
                                               .replace("limits.vmax", None).replace("limits.imax", None))}
    out = {"tmp": str(tmp), "dir": str(tmp / "dir"), "missing": str(tmp / "missing.toml"),
           "study": str(ROOT / "scripts" / "example_studies" / "rigid_vs_optimal.toml")}
    for name, text in files.items():
        (tmp / name).write_text(text)
        out[name.removesuffix(".toml")] = str(tmp / name)
    return out


def _fill(argv: tuple[str, ...], paths: dict) -> list[str]:
    return [re.sub(r"\{(\w+)\}", lambda m: paths[m[1]], a) for a in argv]


@pytest.fixture
def calls(monkeypatch) -> list:
    """Stub every command body: record (command, args) and return 0."""
    recorded = []

    def stub(args):
        recorded.append((args.command, args))
        return 0
    for name in ("_cmd_slew", "_cmd_design", "_cmd_simulate", "_cmd_study"):
        monkeypatch.setattr(cli, name, stub)
    return recorded


def run(argv: list[str]) -> tuple[int, str, float]:
    """ocp.cli.main in-process: (exit status, stderr, seconds). An exception escaping main fails the test."""
    err, start = io.StringIO(), time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue(), time.perf_counter() - start


def _arrived(args, option: str, value: str) -> bool:
    """The stub got the value as typed (numbers converted, --robust as its absolute bands)."""
    dest = option.lstrip("-").replace("-", "_")
    got = getattr(args, dest)
    if option == "--robust":
        return got == parse_robust(value, load_scene(args.scene))
    if isinstance(got, (int, float)) and not isinstance(got, bool):
        return got == (int(value) if isinstance(got, int) else float(value))
    return got == value


def check(case: Case, code, err: str, seconds: float, calls: list, argv: list[str]) -> None:
    lines = err.splitlines()
    if case.refused_by is None:
        assert code == 0 and err == "" and len(calls) == 1, f"a valid command line was refused: {argv}: {err}"
        command, args = calls[0]
        assert command == argv[0]
        for option, value in zip(argv[4::2], argv[5::2]):
            if option.startswith("--") and value and not value.startswith("--"):
                assert _arrived(args, option, value), (option, value)
        return
    assert code == 2 and not calls, f"not refused (exit {code}): {argv}"
    assert len(lines) == 1 and "Traceback" not in err, err
    match = ONE_LINE.fullmatch(lines[0])
    assert match, f"not 'flexarm: error: <option> = <value>: <reason>': {lines[0]!r}"
    assert match["option"] in case.refused_by.split("|"), (case.refused_by, lines[0])
    assert seconds < 5.0, f"{seconds:.1f} s to refuse {argv}"      # before any expensive work


def test_there_are_at_least_200_mutated_command_lines_both_ways():
    assert len({c.argv for c in CASES}) == len(CASES) >= 600
    assert sum(c.refused_by is not None for c in CASES) >= 400 and sum(c.refused_by is None for c in CASES) >= 150
    assert {c.argv[0] for c in CASES if c.argv} >= {"slew", "design", "simulate", "study"}


@pytest.mark.parametrize("case", CASES, ids=[c.ident for c in CASES])
def test_fuzzed_command_line(case, paths, calls):
    argv = _fill(case.argv, paths)
    code, err, seconds = run(argv)
    check(case, code, err, seconds, calls, argv)


@pytest.mark.exhaustive
def test_fuzzed_command_lines_many_random_combinations(paths, calls):
    for case in generate_cases(n_random=5000, seed=SEED + 1)[-5000:]:
        calls.clear()
        argv = _fill(case.argv, paths)
        check(case, *run(argv), calls, argv)


# ----------------------------------------------------------------------------- the real executable, the issue's cases
ISSUE_CASES = [("--robust", "foo=0.1"), ("--robust", "arm.E=0.1"), ("--robust", "drive.kind=0.1"),
               ("--robust", "EI=abc"), ("--K", "0"), ("--K", "-5"), ("--time", "-1"), ("--time", "0"),
               ("--angle-deg", "nan"), ("--degree", "9"), ("--vmax", "-3")]


def _subprocess(argv: list[str]) -> subprocess.CompletedProcess:
    exe = shutil.which("flexarm")
    cmd = [exe] if exe else [sys.executable, "-m", "ocp.cli"]
    return subprocess.run(cmd + argv, capture_output=True, text=True, timeout=60)


def _check_subprocess(argv: list[str], option: str) -> None:
    start = time.perf_counter()
    run_ = _subprocess(argv)
    seconds = time.perf_counter() - start
    lines = run_.stderr.splitlines()
    assert run_.returncode == 2 and len(lines) == 1 and "Traceback" not in run_.stderr, run_.stderr
    match = ONE_LINE.fullmatch(lines[0])
    assert match and match["option"] == option, lines[0]
    assert seconds < 30, f"{seconds:.1f} s"     # interpreter and CasADi start-up included


def test_an_issue_case_through_the_executable(tmp_path):
    """One of the issue's cases in a real process (interpreter and CasADi start-up: seconds); every one of them,
    and the torque drive's --imax, with -m exhaustive."""
    _check_subprocess(["slew", "em-cantilever", "--robust", "root.K_e=0.1", "--out", str(tmp_path / "o")], "--robust")
    assert not (tmp_path / "o").exists()


@pytest.mark.exhaustive
@pytest.mark.parametrize("argv", [["slew", "em-Ke0.2", option, value] for option, value in ISSUE_CASES]
                         + [["design", "jsv-1m", "--imax", "3"]], ids=" ".join)
def test_every_issue_case_through_the_executable(argv, tmp_path):
    _check_subprocess(argv + ["--out", str(tmp_path / "o")], argv[2])


def test_the_slew_body_gets_the_absolute_band(monkeypatch, tmp_path):
    """The validated --robust reaches optimal_slew as {field: (lo, hi)} absolute values (the stub stops there)."""
    class Reached(Exception):
        pass

    def stop(scene, theta_T, T, vmax, imax, **kw):
        raise Reached(theta_T, T, vmax, imax, kw)
    monkeypatch.setattr(cli, "optimal_slew", stop)
    with pytest.raises(Reached) as got:
        cli.main(["slew", "em-Ke0.2", "--angle-deg", "-45", "--time", "2.2", "--K", "60",
                  "--robust", "EI=0.64:1.44,payload.mass=0.1", "--out", str(tmp_path / "o")])
    theta_T, T, vmax, imax, kw = got.value.args
    assert theta_T == pytest.approx(-math.pi / 4, rel=1e-15) and T == 2.2 and (vmax, imax) == (24.0, 10.0)
    assert kw["K"] == 60 and kw["robust"] == {"arm.EI": pytest.approx((48.0, 108.0), rel=1e-15),
                                              "payload.mass": (0.0, 0.1)}
