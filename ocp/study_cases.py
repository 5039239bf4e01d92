"""Running the cases of a study (``ocp.study``) chunk by chunk: design each task's drive signal, verify it by
simulation on the case's scene, record the metrics as a results.csv row (strings, ``ocp.study_results.csv_value``).

A ``Chunk`` is cases of one model structure (``ocp.study_run.plan_chunks``); ``iter_chunk`` yields its rows, case by
case or a batch's together (``model.batch``), and is what an executor (``ocp.executors``) runs in its workers
(it knows nothing of executors or figures).
A case's own failure never raises: it is recorded in its row (status "failed", the reason in message).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Iterator, NamedTuple

import numpy as np

from model.analysis import first_frequency_hz
from model.batch import BATCH_METHODS, simulate_batch
from model.compiled import compiler
from model.dynamics import build_model, structure_key
from model.errors import FlexarmError
from model.scene import Scene
from model.simulate import simulate
from ocp.baselines import baseline_profile
from ocp.inverse import rigid_design
from ocp.slew import optimal_slew
from ocp.study import BATCH_TASKS, OPTIMAL_COMPILE_MIN_CASES, Case, Study, case_scene
from ocp.study_results import csv_value
from ocp.verify import measured


class Chunk(NamedTuple):
    """Cases of one model structure that one worker runs (its Functions are built once), and whether their
    simulations are compiled. What an executor needs besides running it: ``split`` and ``failed_rows``."""

    cases: list
    compiled: bool

    def split(self) -> list[Chunk]:
        """One chunk a case (to retry the cases of a chunk that failed as a whole)."""
        return [Chunk([case], self.compiled) for case in self.cases]

    def failed_rows(self, reason: str) -> list[dict]:
        """The rows of the chunk's cases recorded as failed for ``reason`` (a worker that died, ...)."""
        return [{"case_id": c.case_id, "index": str(c.index), **{n: csv_value(v) for n, v in c.values},
                 "status": "failed", "message": reason} for c in self.cases]


def _simulate(study: Study, scene: Scene, signal, compiled: bool):
    """The verifying simulation of ``signal`` on ``scene`` over [0, t_end] (a Trajectory, ``success`` False and
    the reason in ``message`` when it fails)."""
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
    return baseline_profile(scene, task, study.theta_T, study.T, study.ei_vtol)[0]


def _design_signal(study: Study, scene: Scene, task: str):
    """The drive signal of a task of BATCH_TASKS: the rigid design of its (shaped) cycloid, step design_dt."""
    return rigid_design(scene, _design_profile(study, scene, task), dt=study.simulate["design_dt"]).signal


def optimal_compile_mode(study: Study, scene: Scene) -> bool | str:
    """``optimal_slew``'s ``compiled`` for the optimal task on a case's ``scene`` (the study's [optimal] table may
    override it): True when a C compiler exists and at least OPTIMAL_COMPILE_MIN_CASES of the study's cases share
    the scene's model structure (``model.dynamics.structure_key``), else "auto" (a cached library only)."""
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
        row = {"case_id": case.case_id, "index": str(case.index), **{n: csv_value(v) for n, v in case.values}}
        scene, f1, messages = None, None, []
        try:
            scene = case_scene(study, case)
            f1 = first_frequency_hz(scene)
            row["f1_hz"] = csv_value(f1)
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
        self.row.update({f"{task}.{k}": csv_value(v) for k, v in metrics.items()})
        self.seconds += metrics["wall_time_s"]

    def fail(self, task: str, exc: BaseException, seconds: float) -> None:
        """Record a task's failure after ``seconds`` [s] spent on it."""
        self.messages.append(f"{task}: {_message(exc)}")
        self.seconds += seconds

    def finish(self) -> dict:
        """The CSV row (strings): status, message and wall_time_s added."""
        return {**self.row, "status": "failed" if self.messages else "ok", "message": "; ".join(self.messages),
                "wall_time_s": csv_value(self.seconds)}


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
    start = time.perf_counter()
    try:
        trajectories = simulate_batch([build_model(scene) for scene, _ in designs], [s for _, s in designs],
                                      study.t_end, compiled=compiled, **_simulate_options(study))
    except Exception:  # noqa: BLE001 (any failure of the batch: isolate the failing case by simulating alone)
        trajectories = [None] * len(designs)
    return trajectories, (time.perf_counter() - start) / len(designs)


def iter_chunk(study: Study, chunk: Chunk) -> Iterator[dict]:
    """The CSV rows of a chunk's cases (of one model structure: its Functions are built once), as they finish:
    case by case, or a batch's rows together when the study is ``batched``."""
    cases, compiled = chunk
    if batched(study) and len(cases) > 1:
        yield from run_batch(study, cases, compiled)
    else:
        for case in cases:
            yield run_case(study, case, compiled)
