"""Batch parameter studies: one base scene, a sweep of dotted scene fields, a list of tasks per case.

A study file (TOML, read with ``tomllib``)::

    base = "em-cantilever"            # a preset name or a scene file (a relative path is taken from the study file)
    name = "payload-vs-Ke"            # optional, default: the study file's stem
    [slew]                            # the manoeuvre of every case
    angle_deg = 45.0                  # required [deg]
    time = 4.0                        # required: slew time T [s]
    vmax = 24.0                       # optional limits [V], [A] (default: the base scene's [limits])
    imax = 10.0
    t_end = 8.0                       # optional: simulated horizon [s] (default 2 T; residual window [T, t_end])
    [set]                             # optional: fixed dotted fields applied to the base (checked before running)
    "model.modes" = 2
    [sweep]
    kind = "grid"                     # "grid": the product of the lists; "random" / "lhs": samples = N, seed = S
    samples = 20                      #   (then every parameter is a range [lo, hi], drawn uniformly)
    seed = 1
    [sweep.params]
    "payload.mass" = [0.0, 0.1, 0.2]  # any scene field by its dotted name; K_e accepts "inf"
    "root.K_e" = [0.2, 10.0, "inf"]
    [tasks]
    run = ["rigid", "zv", "optimal"]  # see TASKS
    ei_vtol = 0.05                    # optional: the EI shaper's tolerated residual
    [simulate]                        # optional verification settings (defaults: SIMULATE_DEFAULTS)
    rtol = 1e-6
    method = "adams"                  # "cvodes" | "adams" | "idas"
    compiled = "auto"                 # true | false | "auto" (compile a structure's right-hand side when it
                                      #   has at least COMPILE_MIN_CASES cases and a C compiler exists)
    output_dt = 0.002                 # output grid step of the verification [s]
    design_dt = 0.001                 # sampling step of the rigid/shaped designs [s]
    [optimal]                         # optional keyword arguments of ocp.slew.optimal_slew (default: its own
    K = 200                           #   defaults: mesh refinement and its high-fidelity check, several s a case;
    verify_result = false             #   a fixed fine K without its verification is much faster)

Every key is checked before anything runs: an unknown key, scene field or task, or a malformed sweep raises
``InputError`` naming the key. A *value* the physics rejects (``root.K_e = -1``) is not a study error: that case
is recorded as failed with the scene's validation message, and the others run.

Tasks (each verified by simulation on the case's own scene over [0, t_end], the same way for every design):

* ``rigid``: the rigid inverse design of a cycloidal slew (``ocp.inverse.rigid_design``);
* ``zv``, ``zvd``, ``ei``, ``mzv``, ``ei2``: the cycloid shaped (``ocp.shaping``) for the drive-connected first
  mode (``ocp.baselines.shaper_tuning``), same total time T;
* ``optimal``: ``ocp.slew.optimal_slew``, plus its solver status, iterations, total solve time [s], final
  number of intervals K, the solver that produced the result ("fatrop", or "ipopt" also when fatrop fell back to
  it) and the result's note (why fatrop fell back, mesh refinements, ...; empty when nothing was to say); a study
  of OPTIMAL_COMPILE_MIN_CASES cases or more of one model structure compiles the NLP's stage derivatives.

When every task is one of BATCH_TASKS (its signal is designed before it is simulated) and the method is adaptive,
the cases of one model structure are simulated in batches of up to ``model.batch.BATCH_SIZE`` (per task one
stacked integration, ``model.batch.simulate_batch``, with the same rtol and atol: each case's error is of the
order of its own run's, and its metrics agree with a single run's within what the tolerance resolves). A batch
whose integration fails is simulated again case by case, so a failing case is recorded with its own message and
the others complete. A batch is the chunk a worker runs (``ocp.study_run.plan_chunks``), cut from the cases still
to run whatever the executor and the number of workers, so every executor gives the same results.

Per task the metrics (CSV columns ``<task>.<metric>``, SI units) are TASK_METRICS: residual_amplitude [m]
(half peak-to-peak tip deflection over [T, t_end]), residual_frequency_hz (its FFT peak), current_peak_hz
(FFT peak of the armature current over the same window: the monitoring signal), peak_current [A] and
peak_voltage [V] over the run, angle_error [rad] (theta(T) - theta_T), final_angle_error [rad] (at t_end),
within_limits (1/0: the limit verdict of ``ocp.verify`` on the re-simulated signals: |V| or, for a torque drive,
|torque| within vmax and |i| within imax, tolerance ``ocp.verify.LIMIT_RTOL``), wall_time_s, peak_torque [N m],
verified (1/0: the design's whole verdict, ``ocp.verify.Verification.verdict``; an optimal design that fails it
fails the case, with the reason in the message); a case also records f1_hz, the first coupled natural frequency
of its scene.

Results stream to ``DIR/results.csv`` (one row a case, flushed per row); rerunning with the same DIR skips
the cases already there (keyed by ``case_id``, a hash of the case's scene values, tasks, slew and settings).
``DIR/study.json`` records the definition and the code that ran it (``ocp.study_results.code_fingerprint``:
flexarm's version and the defaults that decide the results); a rerun refuses to add rows to results made by other
code.
``DIR/figures/`` holds the metrics against the swept parameters (``ocp.report.study_figures``).
Executors (``ocp.executors``): serial, local processes, Dask distributed.

This module is the definition (the file format above, ``Study``, ``Case``); ``ocp.study_cases`` runs the cases
of a chunk, ``ocp.study_run`` a whole study (``run_study``), ``ocp.study_results`` holds its files.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.stats import qmc

from model.errors import FlexarmError, InputError
from model.scene import TABLES, Scene, load_scene, scene_to_dict
from model.simulate import METHODS
from ocp.slew import optimal_slew

TASKS = ("rigid", "zv", "zvd", "ei", "mzv", "ei2", "optimal")
BATCH_TASKS = ("rigid", "zv", "zvd", "ei", "mzv", "ei2")
"""Tasks whose drive signal is designed before it is simulated: a study of only these is simulated in batches."""
SWEEP_KINDS = ("grid", "random", "lhs")
TASK_METRICS = ("residual_amplitude", "residual_frequency_hz", "current_peak_hz", "peak_current", "peak_voltage",
                "angle_error", "final_angle_error", "within_limits", "wall_time_s", "peak_torque", "verified")
OPTIMAL_METRICS = ("status", "iterations", "solve_time_s", "K", "solver", "note")
OPTIMAL_COMPILE_MIN_CASES = 20
"""From this many cases of one model structure on, the optimal task compiles the NLP's stage derivatives
(``optimal_slew(compiled=True)``, once per model structure, cached on disk) unless the study's [optimal] table says
otherwise: 15-40 s of compiling (2 modes) against ~1 s saved a solve, so only cases sharing the library count.
(Not COMPILE_MIN_CASES below: that one is for simulations.)"""
SIMULATE_DEFAULTS = {"rtol": 1e-6, "atol": 1e-8, "method": "adams", "compiled": "auto", "output_dt": 2e-3,
                     "design_dt": 1e-3}
COMPILE_MIN_CASES = 40
"""With ``compiled = "auto"``, a structure's right-hand side is compiled (seconds, cached on disk) only when at
least this many cases share it: each compiled simulation saves ~0.05-0.1 s."""

_TOP_KEYS = ("base", "name", "slew", "set", "sweep", "tasks", "simulate", "optimal")
_SLEW_KEYS = ("angle_deg", "time", "vmax", "imax", "t_end")
_SWEEP_KEYS = ("kind", "samples", "seed", "params")
_TASK_KEYS = ("run", "ei_vtol")
_OPTIMAL_FIXED = ("scene", "theta_T", "T", "vmax", "imax")


@dataclass(frozen=True)
class Case:
    """One case: its position in the study, the swept values ((dotted name, value) pairs, as in the study
    file: numbers or strings such as "inf") and its id (hash of values, tasks, slew, base and settings)."""

    index: int
    values: tuple
    case_id: str

    def as_dict(self) -> dict:
        return dict(self.values)


@dataclass(frozen=True)
class Study:
    """A parsed, checked study (see the module docstring). ``base_scene`` already has ``[set]`` applied."""

    name: str
    base: str
    base_scene: Scene
    angle_deg: float
    T: float
    vmax: float | None
    imax: float | None
    t_end: float
    sweep_kind: str
    params: tuple            # ((dotted name, list of values | (lo, hi)), ...)
    samples: int | None
    seed: int | None
    tasks: tuple[str, ...]
    ei_vtol: float
    simulate: dict
    optimal: dict
    fixed: dict
    definition: dict = field(compare=False, hash=False, default_factory=dict)

    @property
    def theta_T(self) -> float:
        """Slew angle [rad]."""
        return math.radians(self.angle_deg)

    @property
    def n_cases(self) -> int:
        """The number of cases."""
        if self.sweep_kind == "grid":
            return math.prod(len(values) for _, values in self.params)
        return self.samples

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.params)

    def columns(self) -> list[str]:
        """The CSV header of this study's results."""
        cols = ["case_id", "index", *self.param_names, "status", "message", "wall_time_s", "f1_hz"]
        for task in self.tasks:
            extra = OPTIMAL_METRICS if task == "optimal" else ()
            cols += [f"{task}.{m}" for m in (*extra, *TASK_METRICS)]
        return cols

    def _fingerprint(self) -> dict:
        sim = {k: v for k, v in self.simulate.items() if k != "compiled"}   # compiling does not change results
        return {"base": scene_to_dict(self.base_scene), "slew": [self.angle_deg, self.T, self.vmax, self.imax,
                self.t_end], "tasks": list(self.tasks), "ei_vtol": self.ei_vtol, "simulate": sim,
                "optimal": self.optimal if "optimal" in self.tasks else {}}

    def cases(self) -> list[Case]:
        """The cases in study order (grid: the product of the lists, last parameter fastest)."""
        names = self.param_names
        if self.sweep_kind == "grid":
            combos = list(itertools.product(*(values for _, values in self.params)))
        else:
            lo = np.array([r[0] for _, r in self.params], float)
            hi = np.array([r[1] for _, r in self.params], float)
            if self.sweep_kind == "random":
                u = np.random.default_rng(self.seed).uniform(size=(self.samples, len(names)))
            else:
                u = qmc.LatinHypercube(d=len(names), seed=self.seed).random(self.samples)
            combos = [tuple(float(v) for v in row) for row in lo + u * (hi - lo)]
        base = self._fingerprint()
        out = []
        for k, combo in enumerate(combos):
            values = tuple(zip(names, combo))
            key = json.dumps({**base, "values": [[n, _jsonable(v)] for n, v in values]}, sort_keys=True)
            out.append(Case(k, values, hashlib.sha256(key.encode()).hexdigest()[:16]))
        return out

    def to_dict(self) -> dict:
        """The definition as recorded in study.json."""
        return {"name": self.name, "base": self.base, "base_scene": scene_to_dict(self.base_scene),
                "slew": {"angle_deg": self.angle_deg, "time": self.T, "vmax": self.vmax, "imax": self.imax,
                         "t_end": self.t_end},
                "set": {k: _jsonable(v) for k, v in self.fixed.items()},
                "sweep": {"kind": self.sweep_kind, "samples": self.samples, "seed": self.seed,
                          "params": {n: [_jsonable(v) for v in vals] for n, vals in self.params}},
                "tasks": list(self.tasks), "ei_vtol": self.ei_vtol, "simulate": self.simulate,
                "optimal": self.optimal, "columns": self.columns(), "source": self.definition}


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def _table(data: dict, key: str, known: tuple[str, ...], where: str) -> dict:
    raw = data.get(key, {})
    if not isinstance(raw, dict):
        raise InputError(f"{where}: must be a table")
    for k in raw:
        if k not in known:
            raise InputError(f"{where}.{k}: unknown key (known: {', '.join(known)})")
    return raw


def _number(where: str, value, *, positive=False, allow_none=False) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where} = {value!r}: must be a finite number")
    if positive and not value > 0:
        raise InputError(f"{where} = {value!r}: must be > 0")
    return float(value)


def check_field(name: str, where: str = "[sweep.params]") -> None:
    """Raise InputError unless ``name`` is a dotted field of the Scene dataclass tree ("arm.EI", ...)."""
    table, _, key = name.partition(".") if isinstance(name, str) else ("", "", "")
    if table not in TABLES:
        raise InputError(f"{where} {name!r}: unknown scene field (tables: {', '.join(TABLES)})")
    known = [f.name for f in dataclasses.fields(TABLES[table])]
    if key not in known:
        raise InputError(f"{where} {name!r}: unknown scene field (fields of {table}: {', '.join(known)})")


def parse_study(data: dict, name: str = "study", root: Path | None = None) -> Study:
    """Check a study definition (the dict of a study file) and build the Study. Raises InputError naming the key."""
    if not isinstance(data, dict):
        raise InputError("study: must be a TOML table")
    for k in data:
        if k not in _TOP_KEYS:
            raise InputError(f"study key {k!r}: unknown (known: {', '.join(_TOP_KEYS)})")
    base = data.get("base", "em-cantilever")
    if not isinstance(base, str):
        raise InputError(f"base = {base!r}: must be a preset name or a scene file path")
    base_ref = base
    if root is not None and not Path(base).is_absolute() and (root / base).is_file():
        base_ref = str(root / base)
    try:
        scene = load_scene(base_ref)
    except FlexarmError as exc:
        raise InputError(f"base = {base!r}: {exc}") from None
    study_name = data.get("name", name)
    if not isinstance(study_name, str):
        raise InputError(f"name = {study_name!r}: must be a string")

    fixed = _table(data, "set", tuple(data.get("set", {}) if isinstance(data.get("set"), dict) else ()), "[set]")
    for k, v in fixed.items():
        check_field(k, "[set]")
        try:
            scene = scene.replace(k, v)
        except FlexarmError as exc:
            raise InputError(f"[set] {k!r}: {exc}") from None

    slew = _table(data, "slew", _SLEW_KEYS, "[slew]")
    for k in ("angle_deg", "time"):
        if k not in slew:
            raise InputError(f"[slew].{k}: missing key")
    angle = _number("[slew].angle_deg", slew["angle_deg"])
    if angle == 0:
        raise InputError("[slew].angle_deg = 0: the slew must move")
    T = _number("[slew].time", slew["time"], positive=True)
    vmax = _number("[slew].vmax", slew.get("vmax", scene.limits.vmax), positive=True, allow_none=True)
    imax = _number("[slew].imax", slew.get("imax", scene.limits.imax), positive=True, allow_none=True)
    if imax is not None and scene.drive.kind != "voltage":
        raise InputError(f"[slew].imax = {imax!r}: has no meaning for a {scene.drive.kind} drive (vmax bounds the "
                         "torque [N m])")
    t_end = _number("[slew].t_end", slew.get("t_end", 2 * T), positive=True)
    if t_end <= T:
        raise InputError(f"[slew].t_end = {t_end!r}: must exceed the slew time {T!r} s (residual window)")

    sweep = _table(data, "sweep", _SWEEP_KEYS, "[sweep]")
    kind = sweep.get("kind", "grid")
    if kind not in SWEEP_KINDS:
        raise InputError(f"[sweep].kind = {kind!r}: must be one of {', '.join(SWEEP_KINDS)}")
    raw_params = sweep.get("params", {})
    if not isinstance(raw_params, dict) or not raw_params:
        raise InputError("[sweep.params]: must be a table of at least one dotted scene field")
    samples = seed = None
    if kind == "grid":
        for k in ("samples", "seed"):
            if k in sweep:
                raise InputError(f"[sweep].{k}: only for kind = \"random\" or \"lhs\"")
    else:
        samples, seed = sweep.get("samples"), sweep.get("seed", 0)
        for k, v in (("samples", samples), ("seed", seed)):
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if k == "samples" else 0):
                raise InputError(f"[sweep].{k} = {v!r}: must be an integer {'>= 1' if k == 'samples' else '>= 0'}"
                                 f" (kind = {kind!r})")
    params = []
    for pname, values in raw_params.items():
        check_field(pname)
        where = f"[sweep.params] {pname!r}"
        if kind == "grid":
            if not isinstance(values, list) or not values:
                raise InputError(f"{where} = {values!r}: a grid needs a non-empty list of values")
            for v in values:
                if isinstance(v, (dict, list)):
                    raise InputError(f"{where}: value {v!r} must be a number, string or boolean")
            params.append((pname, tuple(values)))
        else:
            if not (isinstance(values, list) and len(values) == 2):
                raise InputError(f"{where} = {values!r}: kind = {kind!r} needs a range [lo, hi]")
            lo, hi = (_number(where, v) for v in values)
            if not lo < hi:
                raise InputError(f"{where} = {values!r}: the range needs lo < hi")
            params.append((pname, (lo, hi)))

    tasks_t = _table(data, "tasks", _TASK_KEYS, "[tasks]")
    run = tasks_t.get("run", ["rigid"])
    if isinstance(run, str):
        run = [run]
    if not isinstance(run, list) or not run:
        raise InputError(f"[tasks].run = {run!r}: must be a non-empty list of tasks ({', '.join(TASKS)})")
    for t in run:
        if t not in TASKS:
            raise InputError(f"[tasks].run: unknown task {t!r} (known: {', '.join(TASKS)})")
    if len(set(run)) != len(run):
        raise InputError(f"[tasks].run = {run!r}: a task is listed twice")
    ei_vtol = _number("[tasks].ei_vtol", tasks_t.get("ei_vtol", 0.05), positive=True)

    sim = {**SIMULATE_DEFAULTS, **_table(data, "simulate", tuple(SIMULATE_DEFAULTS), "[simulate]")}
    for k in ("rtol", "atol", "output_dt", "design_dt"):
        sim[k] = _number(f"[simulate].{k}", sim[k], positive=True)
    if sim["method"] not in METHODS:
        raise InputError(f"[simulate].method = {sim['method']!r}: must be one of {', '.join(METHODS)}")
    if sim["compiled"] not in (True, False, "auto"):
        raise InputError(f"[simulate].compiled = {sim['compiled']!r}: must be true, false or \"auto\"")

    optimal = data.get("optimal", {})
    if not isinstance(optimal, dict):
        raise InputError("[optimal]: must be a table")
    if "optimal" in run:
        accepted = [p for p in inspect.signature(optimal_slew).parameters if p not in _OPTIMAL_FIXED]
        for k in optimal:
            if k not in accepted:
                raise InputError(f"[optimal].{k}: unknown option of optimal_slew (known: {', '.join(accepted)})")
    elif optimal:
        raise InputError("[optimal]: options given but 'optimal' is not in [tasks].run")
    return Study(study_name, base, scene, angle, T, vmax, imax, t_end, kind, tuple(params), samples, seed,
                 tuple(run), ei_vtol, sim, dict(optimal), dict(fixed), definition=data)


def load_study(path: str | Path) -> Study:
    """Read and check a study file (see the module docstring). Raises InputError naming the key."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"study file {path}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"study file {path}: not valid TOML ({exc})") from None
    return parse_study(data, name=path.stem, root=path.parent)


def case_scene(study: Study, case: Case) -> Scene:
    """The case's scene: the base with the swept values applied (SceneError if the physics rejects one)."""
    scene = study.base_scene
    for name, value in case.values:
        scene = scene.replace(name, value)
    return dataclasses.replace(scene, name=f"{study.name}-{case.index}")

