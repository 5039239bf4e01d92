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
the others complete. A batch is the chunk a worker runs (``plan_chunks``), cut from the cases still to run
whatever the executor and the number of workers, so every executor gives the same results.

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
``DIR/study.json`` records the definition and the code that ran it (``code_fingerprint``: flexarm's version and
the defaults that decide the results); a rerun refuses to add rows to results made by other code.
``DIR/figures/`` holds the metrics against the swept parameters.
Executors (``ocp.executors``): serial, local processes, Dask distributed.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import inspect
import itertools
import json
import math
import os
import platform
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from model.errors import FlexarmError, InputError
from model.scene import TABLES, Scene, load_scene, scene_to_dict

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


# --------------------------------------------------------------------------------------------- definition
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
                import scipy.stats.qmc
                u = scipy.stats.qmc.LatinHypercube(d=len(names), seed=self.seed).random(self.samples)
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
    from model.simulate import METHODS
    if sim["method"] not in METHODS:
        raise InputError(f"[simulate].method = {sim['method']!r}: must be one of {', '.join(METHODS)}")
    if sim["compiled"] not in (True, False, "auto"):
        raise InputError(f"[simulate].compiled = {sim['compiled']!r}: must be true, false or \"auto\"")

    optimal = data.get("optimal", {})
    if not isinstance(optimal, dict):
        raise InputError("[optimal]: must be a table")
    if "optimal" in run:
        from ocp.slew import optimal_slew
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


# --------------------------------------------------------------------------------------------- one case
def case_scene(study: Study, case: Case) -> Scene:
    """The case's scene: the base with the swept values applied (SceneError if the physics rejects one)."""
    scene = study.base_scene
    for name, value in case.values:
        scene = scene.replace(name, value)
    return dataclasses.replace(scene, name=f"{study.name}-{case.index}")


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return "inf" if v == math.inf else f"{v:.10g}"
    if isinstance(v, (np.floating, np.integer)):
        return _fmt(v.item())
    return str(v)


def _simulate(study: Study, scene: Scene, signal, compiled: bool):
    """The verifying simulation of ``signal`` on ``scene`` over [0, t_end] (a Trajectory, ``success`` False and
    the reason in ``message`` when it fails)."""
    from model.simulate import simulate
    return simulate(scene, signal, study.t_end, compiled=compiled, **_simulate_options(study))


def _simulate_options(study: Study) -> dict:
    """Output grid (step output_dt over [0, t_end]), rtol, atol and method of every verifying simulation."""
    sim = study.simulate
    t_out = np.linspace(0.0, study.t_end, int(round(study.t_end / sim["output_dt"])) + 1)
    return {"t_out": t_out, "rtol": sim["rtol"], "atol": sim["atol"], "method": sim["method"]}


def _metrics(study: Study, scene: Scene, signal, traj, solver_status: str | None = None) -> dict:
    """TASK_METRICS (but wall_time_s) of a signal's verifying Trajectory, with its verdict (``ocp.verify``:
    within_limits on the re-simulated signals, verified) and, when it fails, ``verdict_failure`` (the reason);
    FlexarmError if the simulation failed."""
    from ocp.verify import measured
    if not traj.success:
        raise FlexarmError(f"simulation failed: {traj.message}")
    v = measured(scene, signal, traj, study.T, study.theta_T, study.t_end)
    m, verdict = v.metrics, v.verdict(study.vmax, study.imax, solver_status)
    peaks = {"voltage": v.peak_voltage, "current": v.peak_current, "torque": v.peak_torque}
    out = {"residual_amplitude": m.residual_amplitude, "residual_frequency_hz": m.residual_frequency_hz,
           "current_peak_hz": m.current_residual_frequency_hz, "peak_current": peaks["current"],
           "peak_voltage": peaks["voltage"], "angle_error": m.angle_error_T,
           "final_angle_error": m.final_angle_error, "within_limits": verdict.limits.within_limits,
           "peak_torque": peaks["torque"], "verified": verdict.ok}
    if not verdict.ok:
        out["verdict_failure"] = verdict.reason
    return out


def _design_profile(study: Study, scene: Scene, task: str):
    """The cycloid of the study's slew, through the task's shaper (``ocp.shaping``) tuned as the main job's
    baselines are (``ocp.baselines.shaper_tuning``: the drive-connected first mode, damping included)."""
    from ocp.baselines import baseline_profile
    return baseline_profile(scene, task, study.theta_T, study.T, study.ei_vtol)[0]


def _design_signal(study: Study, scene: Scene, task: str):
    """The drive signal of a task of BATCH_TASKS: the rigid design of its (shaped) cycloid, step design_dt."""
    from ocp.inverse import rigid_design
    return rigid_design(scene, _design_profile(study, scene, task), dt=study.simulate["design_dt"]).signal


def optimal_compile_mode(study: Study, scene: Scene) -> bool | str:
    """``optimal_slew``'s ``compiled`` for the optimal task on a case's ``scene`` (the study's [optimal] table may
    override it): True when a C compiler exists and at least OPTIMAL_COMPILE_MIN_CASES of the study's cases share
    the scene's model structure (``model.dynamics.structure_key``), else "auto" (a cached library only)."""
    from model.compiled import compiler
    from model.dynamics import structure_key
    if study.n_cases < OPTIMAL_COMPILE_MIN_CASES or compiler() is None:
        return "auto"
    key, shared = structure_key(scene), 0
    for case in study.cases():
        try:
            shared += structure_key(case_scene(study, case)) == key
        except FlexarmError:     # an invalid case shares nothing
            continue
        if shared >= OPTIMAL_COMPILE_MIN_CASES:
            return True
    return "auto"


def run_task(study: Study, scene: Scene, task: str, compiled: bool) -> dict:
    """One task on one scene: the design, its verification, the metrics (raises FlexarmError on failure)."""
    start = time.perf_counter()
    out = {}
    if task == "optimal":
        from ocp.slew import optimal_slew   # imported when used: it loads the transcription machinery
        kw = {"compiled": optimal_compile_mode(study, scene), **study.optimal}
        res = optimal_slew(scene, study.theta_T, study.T, study.vmax, study.imax, **kw)
        signal = res.signal
        out.update(status=res.status, iterations=res.iterations, solve_time_s=res.total_solve_time_s, K=res.K,
                   solver=res.solver, note=res.note)
        status = res.status
    else:
        signal, status = _design_signal(study, scene, task), None
    out.update(_metrics(study, scene, signal, _simulate(study, scene, signal, compiled), status))
    out["wall_time_s"] = time.perf_counter() - start
    return out


@dataclass
class _CaseRun:
    """A case being run: its CSV row so far (strings), its scene and f1 [Hz] (scene None when it is invalid),
    the messages of its failures and the time spent on it [s]."""

    row: dict
    scene: Scene | None
    f1: float | None
    messages: list
    seconds: float

    @classmethod
    def start(cls, study: Study, case: Case) -> "_CaseRun":
        """The row's case columns, the case's scene and its first frequency (a failure is recorded)."""
        start = time.perf_counter()
        row = {"case_id": case.case_id, "index": str(case.index), **{n: _fmt(v) for n, v in case.values}}
        scene, f1, messages = None, None, []
        try:
            scene = case_scene(study, case)
            from model.analysis import first_frequency_hz
            f1 = first_frequency_hz(scene)
            row["f1_hz"] = _fmt(f1)
        except Exception as exc:  # noqa: BLE001 (a bad case must never stop the study)
            scene = None
            messages.append(_message(exc))
        return cls(row, scene, f1, messages, time.perf_counter() - start)

    def done(self, task: str, metrics: dict) -> None:
        """Record a task's metrics (their wall_time_s [s] counts to the case's). An optimal design that failed its
        verdict fails the case (its metrics are kept); a baseline's failed verdict is only marked (verified 0)."""
        metrics = dict(metrics)
        failure = metrics.pop("verdict_failure", "")
        if failure and task == "optimal":
            self.messages.append(f"optimal: not verified: {failure}")
        self.row.update({f"{task}.{k}": _fmt(v) for k, v in metrics.items()})
        self.seconds += metrics["wall_time_s"]

    def fail(self, task: str, exc: BaseException, seconds: float) -> None:
        """Record a task's failure after ``seconds`` [s] spent on it."""
        self.messages.append(f"{task}: {_message(exc)}")
        self.seconds += seconds

    def finish(self) -> dict:
        """The CSV row (strings): status, message and wall_time_s added."""
        return {**self.row, "status": "failed" if self.messages else "ok", "message": "; ".join(self.messages),
                "wall_time_s": _fmt(self.seconds)}


def run_case(study: Study, case: Case, compiled: bool = False) -> dict:
    """Run every task of one case; never raises for a case's own failure. Returns the CSV row (strings)."""
    run = _CaseRun.start(study, case)
    for task in study.tasks if run.scene is not None else ():
        start = time.perf_counter()
        try:
            run.done(task, run_task(study, run.scene, task, compiled))
        except Exception as exc:  # noqa: BLE001
            run.fail(task, exc, time.perf_counter() - start)
    return run.finish()


def _message(exc: BaseException) -> str:
    text = " ".join(str(exc).split())[:400]
    return text if isinstance(exc, FlexarmError) else f"{type(exc).__name__}: {text}"


def batched(study: Study) -> bool:
    """Whether the study's cases are simulated in batches: every task in BATCH_TASKS, an adaptive method."""
    from model.batch import BATCH_METHODS
    return set(study.tasks) <= set(BATCH_TASKS) and study.simulate["method"] in BATCH_METHODS


def run_batch(study: Study, cases: list[Case], compiled: bool = False) -> list[dict]:
    """Run every task (all of BATCH_TASKS) of cases of one model structure, each task's simulations as one
    batched integration (``model.batch``); never raises for a case's own failure. Returns the CSV rows (strings);
    a case's task wall_time_s [s] is its design and metrics plus its share (1/B) of the batch's integration."""
    runs = [_CaseRun.start(study, c) for c in cases]
    ready = [r for r in runs if r.scene is not None]
    for task in study.tasks:
        _batched_task(study, task, ready, compiled)
    return [r.finish() for r in runs]


def _batched_task(study: Study, task: str, runs: list[_CaseRun], compiled: bool) -> None:
    """One task on the cases ``runs``: design every signal, simulate them in one batch, record each metrics."""
    designs = []
    for run in runs:
        start = time.perf_counter()
        try:
            designs.append((run, _design_signal(study, run.scene, task), time.perf_counter() - start))
        except Exception as exc:  # noqa: BLE001 (this case's task fails, the others go on)
            run.fail(task, exc, time.perf_counter() - start)
    trajectories, share = _batch_trajectories(study, [(r.scene, s) for r, s, _ in designs], compiled)
    for (run, signal, seconds), traj in zip(designs, trajectories):
        start = time.perf_counter()
        try:
            traj = _simulate(study, run.scene, signal, compiled) if traj is None else traj
            metrics = _metrics(study, run.scene, signal, traj)
        except Exception as exc:  # noqa: BLE001
            run.fail(task, exc, seconds + share + time.perf_counter() - start)
            continue
        run.done(task, {**metrics, "wall_time_s": seconds + share + time.perf_counter() - start})


def _batch_trajectories(study: Study, designs: list[tuple], compiled: bool) -> tuple[list, float]:
    """The Trajectories of (scene, signal) pairs of one structure from one batched integration, and each case's
    share of its time [s]. Nones instead when there is one case or the batch fails (a failing case fails it):
    each case is then simulated alone (``_simulate``), which records its own failure."""
    if len(designs) < 2:
        return [None] * len(designs), 0.0
    from model.batch import simulate_batch
    from model.dynamics import build_model
    start = time.perf_counter()
    try:
        trajectories = simulate_batch([build_model(scene) for scene, _ in designs], [s for _, s in designs],
                                      study.t_end, compiled=compiled, **_simulate_options(study))
    except Exception:  # noqa: BLE001 (any failure of the batch: isolate the failing case by simulating alone)
        trajectories = [None] * len(designs)
    return trajectories, (time.perf_counter() - start) / len(designs)


def iter_chunk(study: Study, cases: list[Case], compiled: bool = False):
    """The CSV rows of a chunk's cases (of one model structure: its Functions are built once), as they finish:
    case by case, or a batch's rows together when the study is ``batched``."""
    if batched(study) and len(cases) > 1:
        yield from run_batch(study, cases, compiled)
    else:
        for case in cases:
            yield run_case(study, case, compiled)


def run_chunk(study: Study, cases: list[Case], compiled: bool = False) -> list[dict]:
    """The CSV rows of a chunk's cases (``iter_chunk``), all at once (for worker processes)."""
    return list(iter_chunk(study, cases, compiled))


# --------------------------------------------------------------------------------------------- results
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


# --------------------------------------------------------------------------------------------- running
@dataclass(frozen=True)
class StudyRun:
    """What one run did: total cases, skipped (already in results.csv), computed now, failed now, wall time [s],
    the executor, and the files written."""

    total: int
    skipped: int
    computed: int
    failed: int
    wall_time_s: float
    executor: str
    results: Path
    figures: tuple = ()

    def to_dict(self) -> dict:
        return {k: (str(v) if isinstance(v, Path) else ([str(p) for p in v] if k == "figures" else v))
                for k, v in dataclasses.asdict(self).items()}


def plan_chunks(study: Study, cases: list[Case], workers: int, chunk_size: int | None = None) -> list[tuple]:
    """Group cases by model structure (``model.dynamics.structure_key``) and cut each group into chunks
    ``(cases, compiled)``: a chunk runs in one worker, which builds its structure's Functions once. Cases
    whose scene is invalid form their own chunks (they fail fast). A ``batched`` study's chunks are its batches:
    equal parts of at most BATCH_SIZE cases of a group, whatever the number of workers; otherwise chunks of at
    most 25 cases, two a worker where a group allows it. ``chunk_size`` fixes the size instead."""
    from model.batch import BATCH_SIZE
    from model.compiled import compiler
    from model.dynamics import structure_key
    groups: dict = {}
    for case in cases:
        try:
            key = structure_key(case_scene(study, case))
        except Exception:  # noqa: BLE001 (recorded as failed by run_case)
            key = "invalid"
        groups.setdefault(key, []).append(case)
    mode = study.simulate["compiled"]
    chunks = []
    for key, group in groups.items():
        compiled = bool(mode) if mode != "auto" else (len(group) >= COMPILE_MIN_CASES and compiler() is not None)
        if chunk_size:
            size = chunk_size
        elif batched(study):
            size = math.ceil(len(group) / math.ceil(len(group) / BATCH_SIZE))
        else:
            size = max(1, min(25, math.ceil(len(group) / (2 * max(1, workers)))))
        chunks += [(group[i:i + size], compiled and key != "invalid") for i in range(0, len(group), size)]
    return chunks


def code_fingerprint() -> dict:
    """The code behind a study's results, recorded in study.json as "code": ``flexarm_version``; ``defaults``:
    the default arguments of ``ocp.slew.optimal_slew``, its objective weights and mesh refinement tolerance,
    Ipopt's options (``ocp.collocation.IPOPT_OPTIONS``) and SIMULATE_DEFAULTS, as JSON values; ``digest``: a hash
    of both. ``libraries``: the Python, CasADi, NumPy and SciPy versions, for information only (not in the digest:
    upgrading them changes no default of flexarm). tests/test_committed_results.py checks docs/studies with it."""
    from importlib.metadata import PackageNotFoundError, version

    import casadi
    import scipy

    from ocp import collocation, slew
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


def _check_same_code(out: Path, code: dict) -> None:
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


def run_study(study: Study, out: str | Path, *, workers: int | None = None, dask: str | None = None,
              progress: bool = True, figures: bool = True, max_cases: int | None = None,
              retry_failed: bool = False, chunk_size: int | None = None) -> StudyRun:
    """Run (or resume) a study into folder ``out``: results.csv, study.json, figures/.

    Executor: ``dask`` = a scheduler address or "local:N" (a LocalCluster of N single-threaded worker
    processes); else ``workers`` = 1 runs serially in this process, N > 1 (default os.cpu_count()) in local
    processes. Cases already in results.csv are skipped (failed ones too, unless ``retry_failed``);
    ``max_cases`` stops after that many new cases (a partial run; rerun to finish).
    """
    from ocp import executors
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = study.cases()
    code = code_fingerprint()
    _check_same_code(out, code)
    results = ResultsFile(out / "results.csv", study.columns())
    (out / "study.json").write_text(json.dumps({**study.to_dict(), "code": code}, indent=2, default=_jsonable)
                                    + "\n")
    done = {cid for cid, r in results.previous.items() if not (retry_failed and r.get("status") == "failed")}
    todo = [c for c in cases if c.case_id not in done]
    skipped = len(cases) - len(todo)
    if max_cases is not None:
        todo = todo[:max_cases]
    if dask:
        name, n_workers = "dask", executors.dask_workers(dask)
    else:
        n_workers = (os.cpu_count() or 1) if workers is None else workers
        if n_workers < 1:
            raise InputError(f"--workers {n_workers}: must be >= 1")
        name = "serial" if n_workers == 1 or len(todo) <= 1 else "processes"
    chunks = plan_chunks(study, todo, n_workers, chunk_size)
    bar = executors.Progress(len(todo), skipped, enabled=progress)
    counts = {"computed": 0, "failed": 0}
    start = time.perf_counter()

    def on_row(row: dict) -> None:
        results.append(row)
        counts["computed"] += 1
        counts["failed"] += row["status"] == "failed"
        bar.update(row["status"] == "failed")

    try:
        if name == "dask":
            executors.run_dask(study, chunks, dask, on_row)
        elif name == "serial":
            executors.run_serial(study, chunks, on_row)
        else:
            executors.run_processes(study, chunks, n_workers, on_row)
    finally:
        results.close()
        bar.close()
    figs = ()
    if figures:
        figs = tuple(study_figures(out / "figures", study, read_results(out / "results.csv")))
    return StudyRun(len(cases), skipped, counts["computed"], counts["failed"], time.perf_counter() - start,
                    name, out / "results.csv", figs)


# --------------------------------------------------------------------------------------------- figures
FIGURE_METRICS = ("residual_amplitude", "peak_current", "peak_voltage", "residual_frequency_hz", "current_peak_hz",
                  "solve_time_s")
_UNITS = {"residual_amplitude": "m", "peak_current": "A", "peak_voltage": "V", "residual_frequency_hz": "Hz",
          "current_peak_hz": "Hz", "solve_time_s": "s"}


def _value(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _axis(study: Study, name: str, rows: list[dict]):
    """Positions and tick labels of a swept parameter: numeric, or categorical when a value is not finite."""
    labels = [r[name] for r in rows]
    nums = np.array([_value(t) for t in labels])
    if study.sweep_kind == "grid":
        order = [_fmt(v) if not isinstance(v, str) else v for v in dict(study.params)[name]]
        if not np.all(np.isfinite(nums)):
            pos = np.array([order.index(t) if t in order else math.nan for t in labels], float)
            return pos, order, True
    return nums, None, False


def study_figures(folder: str | Path, study: Study, rows: list[dict]) -> list[Path]:
    """The metrics against the swept parameters, one PNG a metric: lines (one a task) for a 1-D sweep, heat maps
    (one a task) for a 2-D grid, scatter plots against each parameter otherwise. Failed cases are left out."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r.get("status") == "ok"]
    names = study.param_names
    written = []
    if not ok:
        return written
    for metric in FIGURE_METRICS:
        tasks = [t for t in study.tasks if f"{t}.{metric}" in ok[0]
                 and np.any(np.isfinite([_value(r[f"{t}.{metric}"]) for r in ok]))]
        if not tasks:
            continue
        label = f"{metric} [{_UNITS[metric]}]"
        if len(names) == 2 and study.sweep_kind == "grid":
            (xn, xv), (yn, yv) = study.params
            fig, axes = plt.subplots(1, len(tasks), figsize=(4.6 * len(tasks), 3.8), squeeze=False)
            xl = [v if isinstance(v, str) else _fmt(v) for v in xv]
            yl = [v if isinstance(v, str) else _fmt(v) for v in yv]
            for ax, task in zip(axes[0], tasks):
                grid = np.full((len(yl), len(xl)), math.nan)
                for r in ok:
                    if r[xn] in xl and r[yn] in yl:
                        grid[yl.index(r[yn]), xl.index(r[xn])] = _value(r[f"{task}.{metric}"])
                im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
                ax.set(xticks=range(len(xl)), xticklabels=xl, yticks=range(len(yl)), yticklabels=yl,
                       xlabel=xn, ylabel=yn, title=task)
                fig.colorbar(im, ax=ax, label=label)
        else:
            fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 3.6), squeeze=False)
            for ax, name in zip(axes[0], names):
                pos, ticks, categorical = _axis(study, name, ok)
                for task in tasks:
                    y = np.array([_value(r[f"{task}.{metric}"]) for r in ok])
                    order = np.argsort(pos, kind="stable")
                    if len(names) == 1:
                        ax.plot(pos[order], y[order], "o-", label=task)
                    else:
                        ax.plot(pos, y, "o", ms=3, alpha=0.7, label=task)
                if categorical:
                    ax.set(xticks=range(len(ticks)), xticklabels=ticks)
                ax.set(xlabel=name, ylabel=label)
                ax.grid(True, alpha=0.3)
                ax.legend(fontsize=8)
        fig.suptitle(f"{study.name}: {metric}")
        fig.tight_layout()
        path = folder / f"{metric}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


# --------------------------------------------------------------------------------------------- command line
def add_study_parser(subparsers) -> None:
    """Add ``flexarm study STUDY.toml --out DIR [--workers N] [--dask ADDRESS | --dask local:N]``."""
    p = subparsers.add_parser("study", help="run a batch parameter study (resumable)",
                              description="Run a parameter study file; results stream to DIR/results.csv and a "
                                          "rerun with the same DIR skips finished cases.")
    p.add_argument("study", help="study file (TOML)")
    p.add_argument("--out", required=True, help="output folder (results.csv, study.json, figures/)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: the number of cores; 1 = serial in this process)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help='a Dask scheduler address (tcp://host:8786), or "local:N" to start a LocalCluster of N workers')
    p.add_argument("--max-cases", type=int, default=None, help="stop after this many new cases (rerun to resume)")
    p.add_argument("--retry-failed", action="store_true", help="rerun cases recorded as failed")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_study)


def cmd_study(args) -> int:
    """The ``flexarm study`` command: prints one summary line; exit 0 if every case is ok, 1 if some failed."""
    if args.dask is not None and args.workers is not None:
        raise InputError("--workers and --dask exclude each other (a Dask cluster sizes itself)")
    study = load_study(args.study)
    run = run_study(study, args.out, workers=args.workers, dask=args.dask, progress=not args.quiet,
                    figures=not args.no_figures, max_cases=args.max_cases, retry_failed=args.retry_failed)
    rows = read_results(run.results)
    failed = sum(r["status"] == "failed" for r in rows)
    print(f"study {study.name}: {run.total} cases, {run.skipped} already done, {run.computed} computed "
          f"({run.failed} failed) in {run.wall_time_s:.1f} s with {run.executor}; {failed} failed in all; "
          f"wrote {run.results}")
    return 1 if failed else 0
