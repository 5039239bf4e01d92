"""Executors of a study's chunks (``ocp.study_run.plan_chunks``) and the progress bar.

An executor is given what it runs: the chunks, a chunk runner ``run_chunk(chunk)`` (an iterable of rows, dicts)
and a row sink ``on_row(row)``, called in the calling process as every case finishes (chunks of local processes
and Dask report when the chunk finishes, the serial executor as ``run_chunk`` yields: see
``ocp.study_cases.iter_chunk``). For processes and Dask, ``run_chunk`` and the chunks are pickled to the workers
(a module-level function or a ``functools.partial`` of one, not a closure). A chunk that raises, or whose worker
dies, is retried case by case (``chunk.split()``); a case that still cannot run is recorded as failed with the
reason (``chunk.failed_rows(reason)``). Parallelism is by processes only: Ipopt (optimal slews) is not safe in
several threads of one process.

* serial: in this process;
* processes: ``concurrent.futures.ProcessPoolExecutor`` with the "spawn" start method (no forked CasADi state);
* dask: ``distributed.Client`` of a scheduler address (e.g. a cluster started with ``dask scheduler`` and
  ``dask worker ADDRESS --nthreads 1``), or of a ``LocalCluster(n_workers=N, processes=True,
  threads_per_worker=1)`` started for the run with ``"local:N"``. Dask is an optional extra. Worker processes
  are daemonic: the optimal task's fatrop time cap forks with ``os.fork`` (``ocp.collocation.call_with_time_cap``).
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

from model.errors import InputError


def run_serial(chunks, run_chunk, on_row) -> None:
    """Chunks in this process, each row reported as ``run_chunk`` yields it (a batch's rows together)."""
    for chunk in chunks:
        for row in run_chunk(chunk):
            on_row(row)


def _rows(run_chunk, chunk) -> list[dict]:
    """All the rows of a chunk, what a worker sends back (a generator cannot be pickled)."""
    return list(run_chunk(chunk))


def run_processes(chunks, run_chunk, workers: int, on_row) -> None:
    """Chunks in ``workers`` local processes; after a crash (a worker killed, a segfault), the unfinished
    chunks are retried one case at a time in a fresh pool, and a case that kills its worker again fails."""
    pending, attempt = list(chunks), 0
    while pending:
        attempt += 1
        retry = []
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx) as pool:
            futures = {pool.submit(_rows, run_chunk, chunk): chunk for chunk in pending}
            for fut in as_completed(futures):
                chunk = futures[fut]
                try:
                    rows = fut.result()
                except Exception as exc:  # noqa: BLE001 (BrokenProcessPool, pickling, ...)
                    if attempt == 1:
                        retry += chunk.split()
                    else:
                        for row in chunk.failed_rows(f"worker process failed: {type(exc).__name__}: {exc}"):
                            on_row(row)
                    continue
                for row in rows:
                    on_row(row)
        pending = retry


def dask_workers(spec: str) -> int:
    """Worker count of a --dask value ("local:N" -> N; an address -> 0, the cluster sizes itself)."""
    if spec.startswith("local:"):
        try:
            n = int(spec.split(":", 1)[1])
        except ValueError:
            n = 0
        if n < 1:
            raise InputError(f"--dask {spec!r}: local:N needs a worker count N >= 1")
        return n
    return 0


def _import_distributed():
    try:
        import distributed   # here, not at the top: Dask is an optional extra
    except ImportError:
        raise InputError("--dask needs Dask distributed: pip install 'flexarm[dask]'") from None
    return distributed


def run_dask(chunks, run_chunk, spec: str, on_row) -> None:
    """Chunks as Dask futures on a scheduler address, or on a LocalCluster started for the run ("local:N")."""
    distributed = _import_distributed()
    cluster = None
    if spec.startswith("local:"):
        cluster = distributed.LocalCluster(n_workers=dask_workers(spec), processes=True, threads_per_worker=1,
                                           dashboard_address=None, silence_logs=logging.ERROR)
        client = distributed.Client(cluster)
    else:
        try:
            client = distributed.Client(spec, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--dask {spec!r}: cannot connect to the scheduler ({exc})") from None
    try:
        futures = {client.submit(_rows, run_chunk, chunk, pure=False): chunk for chunk in chunks}
        retry = {}
        for fut in distributed.as_completed(futures):
            try:
                rows = fut.result()
            except Exception:  # noqa: BLE001 (a lost worker, ...): retry case by case
                retry.update({client.submit(_rows, run_chunk, one, pure=False): one for one in futures[fut].split()})
                continue
            for row in rows:
                on_row(row)
        for fut in distributed.as_completed(list(retry)):
            try:
                rows = fut.result()
            except Exception as exc:  # noqa: BLE001
                rows = retry[fut].failed_rows(f"Dask worker failed: {type(exc).__name__}: {exc}")
            for row in rows:
                on_row(row)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


class Progress:
    """A plain-text progress bar on stderr: cases done, failures, rate and estimated time left.

    On a terminal the line is redrawn in place; otherwise a line is printed at most every 5 s and at the end.
    """

    def __init__(self, total: int, skipped: int = 0, enabled: bool = True, stream=None, width: int = 28):
        self.total, self.skipped, self.enabled = total, skipped, enabled and total > 0
        self.stream = stream or sys.stderr
        self.width, self.done, self.failed = width, 0, 0
        self.start = self._last = time.perf_counter()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        if self.enabled:
            self._draw(force=True)

    def text(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        elapsed = time.perf_counter() - self.start
        rate = self.done / elapsed if elapsed > 0 and self.done else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.nan
        eta = "--:--" if math.isnan(left) else _clock(left)
        skipped = f" ({self.skipped} done before)" if self.skipped else ""
        return (f"study [{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total}{skipped}, "
                f"{self.failed} failed, {rate:.2f} cases/s, {eta} left")

    def update(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += bool(failed)
        if self.enabled:
            self._draw(force=self.done == self.total)

    def _draw(self, force: bool = False) -> None:
        now = time.perf_counter()
        if self.tty:
            if force or now - self._last > 0.1:
                self.stream.write("\r" + self.text())
                self.stream.flush()
                self._last = now
        elif force or now - self._last > 5.0:
            self.stream.write(self.text() + "\n")
            self.stream.flush()
            self._last = now

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
