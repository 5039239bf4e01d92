"""Independent jobs of one command in forked processes: ``flexarm slew`` verifies and writes its designs two at a
time on a 2-core machine.

``Forked(fn)`` runs ``fn()`` in a forked child while the parent goes on (``flexarm slew`` verifies the baselines
while it solves the optimal slew); ``fork_map(fn, items)`` is ``[fn(item) for item in items]`` in up to
``workers`` children. The children share the parent's state as it is at the fork (built models, compiled
Functions); only results travel back, pickled through a pipe. Plain ``os.fork`` like
``ocp.collocation.call_with_time_cap``, so ``fn`` may be a closure; serial where forking is not possible.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import sys


_RESERVED = 0
"""CPUs kept for the processes this one runs beside: a ``Forked`` child leaves one to its parent, which goes on."""


def default_workers() -> int:
    """The CPUs this process may run on, less those ``_RESERVED`` for the processes beside it (at least 1)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:          # not Linux
        cpus = os.cpu_count() or 1
    return max(1, cpus - _RESERVED)


class Forked:
    """``fn()`` running in a forked child from construction on; ``result()`` waits for it and returns its value
    (an exception of ``fn`` is raised there, a non-builtin one as a RuntimeError naming it; a child that dies
    raises RuntimeError). Where forking is not possible (``can_fork``), ``fn`` runs in ``result()``."""

    def __init__(self, fn):
        self._fn, self._pid = fn, None
        if not can_fork():
            return
        for stream in (sys.stdout, sys.stderr):      # else what is buffered is written by the child too
            stream.flush()
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:                                 # the child: never returns
            global _RESERVED
            _RESERVED += 1
            os.close(read_fd)
            code = 1
            try:
                try:
                    payload = pickle.dumps((True, fn()))
                except Exception as exc:  # noqa: BLE001 (raised again in the parent)
                    builtin = type(exc).__module__ == "builtins"
                    payload = pickle.dumps((False, exc if builtin else RuntimeError(f"{type(exc).__name__}: {exc}")))
                with open(write_fd, "wb") as pipe:
                    pipe.write(payload)
                code = 0
            finally:
                for stream in (sys.stdout, sys.stderr):
                    stream.flush()
                os._exit(code)
        os.close(write_fd)
        self._pid, self._fd = pid, read_fd

    def cancel(self) -> None:
        """Stop the child and reap it (the result is no longer wanted: ``result()`` raises RuntimeError)."""
        self._fn = None
        if self._pid is not None:
            os.kill(self._pid, signal.SIGKILL)      # a child that has exited is a zombie until reaped: no error
            os.close(self._fd)
            os.waitpid(self._pid, 0)
            self._pid = None

    def result(self):
        if self._fn is None:
            raise RuntimeError("the forked job was cancelled")
        if self._pid is None:
            return self._fn()
        chunks = []
        try:
            while chunk := os.read(self._fd, 1 << 20):
                chunks.append(chunk)
        finally:
            os.close(self._fd)
            status = os.waitpid(self._pid, 0)[1]
        if not (os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0 and chunks):
            raise RuntimeError(f"a forked worker died (status {status})")
        ok, value = pickle.loads(b"".join(chunks))
        if not ok:
            raise value
        return value


def can_fork() -> bool:
    """Whether ``Forked`` forks: ``os.fork`` exists and this is not a daemonic process (a Dask worker, whose
    children would be orphaned on its exit)."""
    return hasattr(os, "fork") and not multiprocessing.current_process().daemon


def fork_map(fn, items, workers: int | None = None) -> list:
    """``[fn(item) for item in items]`` (in order) in up to ``workers`` (default ``default_workers()``) forked
    processes (``Forked``), each taking every workers-th item; serial for one worker or one item."""
    items = list(items)
    workers = min(default_workers() if workers is None else workers, len(items))
    if workers <= 1 or not can_fork():
        return [fn(item) for item in items]
    running = [Forked(lambda w=w: [fn(item) for item in items[w::workers]]) for w in range(workers)]
    results, error = [None] * len(items), None
    for w, child in enumerate(running):        # every child is waited for, also after one failed
        try:
            results[w::workers] = child.result()
        except Exception as exc:  # noqa: BLE001 (the first failure is raised below)
            error = error or exc
    if error is not None:
        raise error
    return results
