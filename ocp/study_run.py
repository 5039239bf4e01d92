"""Running a study (``ocp.study``) into a folder: the cases still to run cut into chunks (``plan_chunks``), run by
an executor (``ocp.executors``: serial, local processes or Dask) with ``ocp.study_cases.iter_chunk``, each row
appended to results.csv as it arrives (``ocp.study_results``), then the figures (``ocp.report.study_figures``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

from model.batch import BATCH_SIZE
from model.compiled import compiler
from model.dynamics import structure_key
from model.errors import InputError
from ocp import executors
from ocp.report import study_figures
from ocp.study import COMPILE_MIN_CASES, Case, Study, case_scene
from ocp.study_cases import Chunk, batched, iter_chunk
from ocp.study_results import ResultsFile, check_same_code, code_fingerprint, read_results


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


def plan_chunks(study: Study, cases: list[Case], workers: int, chunk_size: int | None = None) -> list[Chunk]:
    """Group cases by model structure (``model.dynamics.structure_key``) and cut each group into chunks
    ``Chunk(cases, compiled)``: a chunk runs in one worker, which builds its structure's Functions once. Cases
    whose scene is invalid form their own chunks (they fail fast). A ``batched`` study's chunks are its batches:
    equal parts of at most BATCH_SIZE cases of a group, whatever the number of workers; otherwise chunks of at
    most 25 cases, two a worker where a group allows it. ``chunk_size`` fixes the size instead."""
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
        chunks += [Chunk(group[i:i + size], compiled and key != "invalid") for i in range(0, len(group), size)]
    return chunks


def run_study(study: Study, out: str | Path, *, workers: int | None = None, dask: str | None = None,
              progress: bool = True, figures: bool = True, max_cases: int | None = None,
              retry_failed: bool = False, chunk_size: int | None = None) -> StudyRun:
    """Run (or resume) a study into folder ``out``: results.csv, study.json, figures/.

    Executor: ``dask`` = a scheduler address or "local:N" (a LocalCluster of N single-threaded worker
    processes); else ``workers`` = 1 runs serially in this process, N > 1 (default os.cpu_count()) in local
    processes. Cases already in results.csv are skipped (failed ones too, unless ``retry_failed``);
    ``max_cases`` stops after that many new cases (a partial run; rerun to finish).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = study.cases()
    code = code_fingerprint()
    check_same_code(out, code)
    results = ResultsFile(out / "results.csv", study.columns())
    (out / "study.json").write_text(json.dumps({**study.to_dict(), "code": code}, indent=2) + "\n")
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

    run_chunk = functools.partial(iter_chunk, study)     # picklable: it runs in worker processes
    try:
        if name == "dask":
            executors.run_dask(chunks, run_chunk, dask, on_row)
        elif name == "serial":
            executors.run_serial(chunks, run_chunk, on_row)
        else:
            executors.run_processes(chunks, run_chunk, n_workers, on_row)
    finally:
        results.close()
        bar.close()
    figs = ()
    if figures:
        figs = tuple(study_figures(out / "figures", study, read_results(out / "results.csv")))
    return StudyRun(len(cases), skipped, counts["computed"], counts["failed"], time.perf_counter() - start,
                    name, out / "results.csv", figs)
