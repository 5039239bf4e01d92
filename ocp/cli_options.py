"""The checks of the ``flexarm`` command line (``ocp.cli``): every error a user can cause ends in one line
``flexarm: error: <option> = <value>: <reason>`` and exit status 2, before any work. Fixed ranges are checked by
the argparse types below (``_value``: ANGLE_DEG, TIME, ...), and argparse's own messages are put in that shape
(``Parser``); ranges that depend on the scene or on other options by ``CHECKS[command](args)``, which ``main`` runs
before the command.
"""

from __future__ import annotations

import argparse
import ast
import math
import os
import re
from pathlib import Path

from model.errors import InputError
from model.scene import load_scene
from model.simulate import DriveSignal
from ocp.inverse import check_designable
from ocp.profiles import make_profile
from ocp.robust import parse_robust


class Parser(argparse.ArgumentParser):
    """argparse in the house format: an error is one line ``flexarm: error: <option> = <value>: <reason>``, exit
    status 2. Options are spelled out (no abbreviations: ``--t 2`` is not silently ``--time 2``), and a value
    like ``-1e3``, ``-inf`` or ``-nan`` is a value, not an option (argparse's own test knows ``-12`` and ``-1.5``
    only), so that its type refuses it by name."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(
            r"^-(\d[\d_]*\.?[\d_]*|\.\d[\d_]*)(e[-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)

    def error(self, message: str):
        self.exit(2, f"flexarm: error: {_one_line(message)}\n")


def _shown(text) -> str:
    """A command-line value as typed, quoted when it is empty or not printable (the error stays one line)."""
    text = str(text)
    return text if text.strip() and text.isprintable() else repr(text)


_QUOTED = r"""('.*'|".*")"""     # a value in argparse's message: its repr


def _one_line(message: str) -> str:
    """argparse's error message as ``<option> = <value>: <reason>``."""
    m = re.fullmatch(r"argument (\S+): (.*)", message, re.DOTALL)
    if m:
        option, rest = m.groups()
        if rest.startswith("= "):                       # from _value: value and reason already in place
            return f"{option} {rest}"
        if c := re.fullmatch(rf"invalid choice: {_QUOTED} \(choose from (.*)\)", rest, re.DOTALL):
            return f"{option} = {_shown(ast.literal_eval(c[1]))}: must be one of {c[2].replace(chr(39), '')}"
        if c := re.fullmatch(rf"invalid (int|float) value: {_QUOTED}", rest, re.DOTALL):
            kind = "an integer" if c[1] == "int" else "a number"
            return f"{option} = {_shown(ast.literal_eval(c[2]))}: must be {kind}"
        if c := re.fullmatch(rf"ignored explicit argument {_QUOTED}", rest, re.DOTALL):
            return f"{option} = {_shown(ast.literal_eval(c[1]))}: takes no value"
        if rest.startswith("expected "):                # "expected one argument"
            return f"{option} = (missing): expects a value"
        return f"{option} = (invalid): {_shown(rest)}"
    if m := re.fullmatch(r"the following arguments are required: (.*)", message, re.DOTALL):
        return f"{m[1]} = (missing): is required"
    if m := re.fullmatch(r"unrecognized arguments: (.*)", message, re.DOTALL):
        first, _, rest = m[1].partition(" ")
        if first.startswith("-"):
            option, eq, value = first.partition("=")
            return f"{_shown(option)} = {_shown(value if eq else rest) if (eq or rest) else '(none)'}: unknown option"
        return f"arguments = {_shown(m[1])}: unexpected (see --help)"
    return f"arguments = (invalid): {_shown(message)}"


def _value(kind: type, ok, reason: str):
    """An argparse type: the text as ``kind`` (int, or float: finite only), refused with ``reason`` unless
    ``ok(value)``; the error carries the value as typed."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not math.isfinite(value):
            what = "an integer" if kind is int else "a finite number"
            raise argparse.ArgumentTypeError(f"= {_shown(text)}: must be {what}")
        if not ok(value):
            raise argparse.ArgumentTypeError(f"= {_shown(text)}: {reason}")
        return value
    return parse


DEFAULT_TIME = 4.0       # slew time T [s] of slew and design without --time
MAX_SAMPLES = 10**6      # output samples: the 1 ms grid of a simulation (or verification over 2 T), input.csv
MAX_WORKERS = 256        # local processes or LocalCluster workers; more only oversubscribe a machine
MIN_INTERVALS = 20       # K >= the largest state count (19: 8 modes, hub, current) + 1, else the rest-to-rest NLP
                         # has more equations than unknowns (K = 1, 2 on a 1-mode scene: "infeasible" answers)
ANGLE_DEG = _value(float, lambda v: 1e-3 <= abs(v) <= 3600.0, "must satisfy 1e-3 <= |angle| <= 3600 deg (a "
                   "rest-to-rest slew, either sign, of at most ten turns)")
TIME = _value(float, lambda v: 1e-3 <= v <= 500.0, "must lie in [0.001, 500] s (the verification simulates 2 T on "
              "a 1 ms grid: at most 1e6 samples)")
T_END = _value(float, lambda v: 1e-3 <= v <= 1000.0, "must lie in [0.001, 1000] s (the output grid is 1 ms: at "
               "most 1e6 samples)")
POSITIVE_TIME = _value(float, lambda v: v > 0, "must be > 0 s")
LIMIT = _value(float, lambda v: 1e-12 <= v <= 1e15, "must be a positive limit in [1e-12, 1e15]")
ACCEL_FRACTION = _value(float, lambda v: 0 < v <= 0.5, "must satisfy 0 < accel_fraction <= 0.5")
RTOL = _value(float, lambda v: 1e-15 <= v < 1, "must lie in [1e-15, 1) (double precision cannot do better)")
ATOL = _value(float, lambda v: 1e-20 <= v < 1, "must lie in [1e-20, 1) (CVODES fails at 1e-300: the error weights "
              "overflow)")
INTERVALS = _value(int, lambda v: MIN_INTERVALS <= v <= 4000, f"must be an integer in {MIN_INTERVALS}..4000 (fewer "
                   "intervals over-determine the rest-to-rest NLP; 4000 is 10 x the refinement's cap)")
DEGREE = _value(int, lambda v: 1 <= v <= 5, "must be an integer in 1..5")
RESIDUAL = _value(float, lambda v: 1e-12 <= v <= 10.0, "must be a residual amplitude in [1e-12, 10] m")
CURVE_POINTS = _value(int, lambda v: v == 0 or 3 <= v <= 401, "must be 0 (no curve) or an integer in 3..401")
DASK_ADDRESS = re.compile(r"(?:(?:tcp|tls|ws|wss|ucx)://)?"                      # [scheme://]HOST[:PORT]
                          r"(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)(?::(\d{1,5}))?")


def _refuse(option: str, value, reason: str):
    raise InputError(f"{option} = {_shown(value)}: {reason}")


def _check_path(option: str, text: str, folder: bool) -> None:
    """An output folder that can be made or written (``folder``), or an existing readable file."""
    if "\0" in text:                             # no OS path holds one (pathlib would only answer False)
        _refuse(option, text, "contains a NUL character")
    try:
        path = Path(text)
        if not folder:
            if not (text.strip() and path.is_file() and os.access(path, os.R_OK)):
                _refuse(option, text, "is not a readable file")
            return
        if not text.strip():
            _refuse(option, text, "must name a folder")
        for p in (path, *path.parents):
            if p.exists():
                if not p.is_dir():
                    _refuse(option, text, f"{p} is a file, not a folder")
                if not os.access(p, os.W_OK | os.X_OK):
                    _refuse(option, text, f"cannot write in {p}")
                return
    except InputError:
        raise
    except (OSError, ValueError) as exc:        # a name too long, ...
        _refuse(option, text, f"is not a usable path ({getattr(exc, 'strerror', None) or exc})")


def _check_limits(args, scene) -> None:
    """--vmax bounds the drive's input (V, or N m for a torque drive); --imax needs a motor circuit."""
    kind = scene.drive.kind
    if args.imax is not None and kind != "voltage":
        _refuse("--imax", f"{args.imax:g}", f"has no meaning for {'an' if kind == 'angle' else 'a'} {kind} drive "
                f"(scene {scene.name}: no motor circuit in its model"
                + ("; --vmax bounds the hub torque [N m])" if kind == "torque" else ")"))
    if args.vmax is not None and kind == "angle":
        _refuse("--vmax", f"{args.vmax:g}", f"has no meaning for an angle drive (scene {scene.name}: the hub angle "
                "is prescribed)")


def _default_time(args) -> None:
    """--time defaults to 4 s (a minimum-time slew chooses its own: a given --time is refused there)."""
    if getattr(args, "minimum_time", False):
        if args.time is not None:
            _refuse("--time", f"{args.time:g}", "--minimum-time finds the slew time itself: give one or the other")
    elif args.time is None:
        args.time = DEFAULT_TIME


def _check_slew(args) -> None:
    """The scene-dependent checks of ``flexarm slew``; ``args.robust`` becomes {field: (lo, hi)} (or None)."""
    _default_time(args)
    scene = load_scene(args.scene)
    if scene.drive.kind == "angle":
        _refuse("scene", args.scene, "has an angle drive: optimal slews need a voltage or torque drive")
    _check_limits(args, scene)
    _check_path("--out", args.out, folder=True)
    if args.robust is not None:
        args.robust = parse_robust(args.robust, scene)
    if args.residual_max is not None and not (args.minimum_time and args.robust):
        _refuse("--residual-max", f"{args.residual_max:g}", "is the tolerance of a robust minimum-time slew: give "
                "it with --minimum-time and --robust")


def _check_design(args) -> None:
    _default_time(args)
    scene = load_scene(args.scene)
    _check_limits(args, scene)
    _check_path("--out", args.out, folder=True)
    if args.accel_fraction is not None and args.profile != "trapezoidal":
        _refuse("--accel-fraction", f"{args.accel_fraction:g}", f"only the trapezoidal profile has one (--profile "
                f"is {args.profile})")
    if not args.time / MAX_SAMPLES <= args.dt <= args.time:
        _refuse("--dt", f"{args.dt:g}", f"must lie in [T/1e6, T] = [{args.time / MAX_SAMPLES:g}, {args.time:g}] s "
                "(at most 1e6 samples in input.csv)")
    kw = {} if args.accel_fraction is None else {"accel_fraction": args.accel_fraction}
    try:
        check_designable(scene, make_profile(args.profile, math.radians(args.angle_deg), args.time, **kw))
    except InputError as exc:
        _refuse("--profile", args.profile, str(exc).removeprefix(f"profile {args.profile}: "))


def _check_simulate(args) -> None:
    scene = load_scene(args.scene)
    _check_path("--out", args.out, folder=True)
    if args.input is None:
        if args.hold != "linear":
            _refuse("--hold", args.hold, "applies to an --input signal (the built-in manoeuvre is sampled for a "
                    "linear hold)")
        return
    _check_path("--input", args.input, folder=False)
    try:
        DriveSignal.from_csv(args.input, scene.drive.kind, hold=args.hold)
    except InputError as exc:
        _refuse("--input", args.input, str(exc).removeprefix(f"input file {args.input}: "))


def _check_study(args) -> None:
    _check_path("study", args.study, folder=False)
    _check_path("--out", args.out, folder=True)
    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        _refuse("--workers", args.workers, f"must be an integer in 1..{MAX_WORKERS}")
    if args.max_cases is not None and args.max_cases < 1:
        _refuse("--max-cases", args.max_cases, "must be an integer >= 1")
    if args.dask is None:
        return
    if args.workers is not None:
        _refuse("--workers", args.workers, "excludes --dask (a Dask cluster sizes itself)")
    if args.dask.startswith("local:"):
        n = args.dask.removeprefix("local:")
        if not (n.isdecimal() and 1 <= int(n) <= MAX_WORKERS):
            _refuse("--dask", args.dask, f"local:N needs a worker count N in 1..{MAX_WORKERS}")
    elif not ((m := DASK_ADDRESS.fullmatch(args.dask)) and (m[1] is None or 1 <= int(m[1]) <= 65535)):
        _refuse("--dask", args.dask, "must be a scheduler address [tcp://]HOST[:PORT] (tls, ws, wss, ucx too) or "
                "local:N")


CHECKS = {"slew": _check_slew, "design": _check_design, "simulate": _check_simulate, "study": _check_study}
