"""Independent jobs of one command in forked processes: ``flexarm slew`` verifies and writes its designs two at a
time on a 2-core machine.

``Forked(fn)`` runs ``fn()`` in a forked child while the parent goes on (``flexarm slew`` verifies the baselines
while it solves the optimal slew); ``fork_map(fn, items)`` is ``[fn(item) for item in items]`` in up to
``workers`` children. The children share the parent's state as it is at the fork (built models, compiled
Functions); only results travel back, pickled through a pipe. Plain ``os.fork``, not ``multiprocessing``, so
``fn`` may be a closure and it works in daemonic processes; ``Forked(fn, beside=False).result(timeout)`` is the
fatrop time cap of ``ocp.collocation.call_with_time_cap``.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import select
import signal
import struct
import sys
import time

from model.errors import FlexarmError

_RESERVED = 0
"""CPUs kept for the processes this one runs beside: a ``Forked`` child leaves one to its parent, which goes on."""


def default_workers() -> int:
    """The CPUs this process may run on, less those ``_RESERVED`` for the processes beside it (at least 1)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:          # not Linux
        cpus = os.cpu_count() or 1
    return max(1, cpus - _RESERVED)


class ChildStopped(RuntimeError):
    """A forked child gave no result: ``reason`` is "was stopped at the <cap> s time cap", "died (signal N)" or
    "died (exit status N)"."""

    def __init__(self, reason: str):
        super().__init__(f"the forked child {reason}")
        self.reason = reason


def _flush() -> None:
    """Flush stdout and stderr (else what is buffered is written by a child too); an odd stream is skipped."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 (a closed or odd stream must not stop the work)
            pass


class Forked:
    """``fn()`` running in a forked child from construction on; ``result()`` waits for it and returns its value.

    ``beside`` (default): the parent goes on working beside the child, which therefore leaves it a core
    (``_RESERVED``), and where that does not pay (``can_fork`` False) ``fn`` simply runs in ``result()``. With
    ``beside=False`` the parent only waits (a time cap): it always forks, in daemonic processes too.
    An exception of ``fn`` is raised by ``result()`` (a builtin one as it is, any other as a RuntimeError naming
    it: its unpickling, e.g. an __init__ taking other arguments than exc.args, cannot be relied on); a child that
    dies, or passes ``result``'s ``timeout`` (it is then killed), raises ChildStopped. The child is always
    reaped, also when the wait is interrupted."""

    def __init__(self, fn, beside: bool = True):
        self._fn, self._pid = fn, None
        if beside and not can_fork():
            return
        _flush()
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:                                 # the child: never returns
            global _RESERVED
            _RESERVED += beside
            code = 1
            try:
                os.close(read_fd)
                try:
                    payload = pickle.dumps((True, fn()))
                except Exception as exc:  # noqa: BLE001 (raised again in the parent)
                    builtin = type(exc).__module__ == "builtins"
                    payload = pickle.dumps((False, exc if builtin else RuntimeError(f"{type(exc).__name__}: {exc}")))
                with open(write_fd, "wb") as pipe:
                    pipe.write(payload)
                code = 0
            finally:
                _flush()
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

    def result(self, timeout: float | None = None):
        """fn's value, waiting at most ``timeout`` [s] of wall time (None: as long as it takes)."""
        if self._fn is None:
            raise RuntimeError("the forked job was cancelled")
        if self._pid is None:
            return self._fn()
        pid, self._pid = self._pid, None
        chunks, status = [], None
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            while True:                              # read until EOF (the child closed the pipe) or the deadline
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and (left <= 0 or not select.select([self._fd], [], [], left)[0]):
                    os.kill(pid, signal.SIGKILL)
                    chunks = None
                    break
                chunk = os.read(self._fd, 1 << 20)
                if not chunk:
                    break
                chunks.append(chunk)
            status = os.waitpid(pid, 0)[1]
        finally:
            os.close(self._fd)
            if status is None:                       # interrupted: do not leave the child running or a zombie
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
        if chunks is None:
            raise ChildStopped(f"was stopped at the {timeout:g} s time cap")
        if os.WIFSIGNALED(status):
            raise ChildStopped(f"died (signal {os.WTERMSIG(status)})")
        if os.WEXITSTATUS(status) != 0 or not chunks:
            raise ChildStopped(f"died (exit status {os.WEXITSTATUS(status)})")
        ok, value = pickle.loads(b"".join(chunks))
        if not ok:
            raise value
        return value


def can_fork() -> bool:
    """Whether running a job beside this process pays: ``os.fork`` exists and this is not a daemonic worker (a
    study's process or Dask worker, which already has its core)."""
    return hasattr(os, "fork") and not multiprocessing.current_process().daemon


def fork_map(fn, items, workers: int | None = None) -> list:
    """``[fn(item) for item in items]`` (in order) in up to ``workers`` (default ``default_workers()``) forked
    processes (``Forked``); serial for one worker or one item. Each child takes the next item when it is done
    with one (a ticket from a pipe filled before the fork), so a long item does not hold back the rest (the slew's
    four verifications: 0.3, 3.5, 0.3 and 1.5 s)."""
    items = list(items)
    workers = min(default_workers() if workers is None else workers, len(items))
    if workers <= 1 or not can_fork():
        return [fn(item) for item in items]
    tickets = _tickets(len(items))
    try:
        running = [Forked(lambda: _take(tickets, fn, items)) for _ in range(workers)]
    finally:
        os.close(tickets)
    return _gathered(len(items), [], running)


class ForkedMap:
    """``[fn(item) for item in items]`` begun in one forked child at construction, which the parent joins in
    ``result()``: it takes the items the child has not taken yet (tickets from one pipe, as ``fork_map``'s), then
    waits for the child's. A parent busy with other work meanwhile (``flexarm slew`` solving its optimal slew)
    leaves it all to the child, one done early shares it. Where ``can_fork`` says no, ``result()`` maps serially.
    A failure is raised by ``result()`` after the child is reaped; ``cancel()`` stops the child."""

    def __init__(self, fn, items):
        self._fn, self._items, self._child, self._tickets = fn, list(items), None, None
        if can_fork() and self._items:
            self._tickets = _tickets(len(self._items))
            self._child = Forked(lambda: _take(self._tickets, fn, self._items))

    def result(self) -> list:
        if self._child is None:
            return [self._fn(item) for item in self._items]
        child, self._child = self._child, None
        mine, error = [], None
        try:
            mine = _take(self._tickets, self._fn, self._items)
        except Exception as exc:  # noqa: BLE001 (raised below, once the child is reaped)
            error = exc
        finally:
            os.close(self._tickets)
        results = _gathered(len(self._items), mine, [child])
        if error is not None:
            raise error
        return results

    def cancel(self) -> None:
        if self._child is not None:
            self._child.cancel()
            os.close(self._tickets)
            self._child = None


def _take(tickets: int, fn, items: list) -> list[tuple[int, object]]:
    """[(k, fn(items[k]))] for every ticket k this process takes from ``tickets`` until none is left."""
    done = []
    while ticket := os.read(tickets, _TICKET.size):
        k, = _TICKET.unpack(ticket)
        done.append((k, fn(items[k])))
    return done


def _gathered(n: int, done: list, running: list) -> list:
    """The n results in order from ``done`` [(k, value)] and from every child of ``running`` (``_take``'s lists),
    each child waited for, also after one failed; the first failure is raised."""
    results, error = [None] * n, None
    for k, value in done:
        results[k] = value
    for child in running:
        try:
            for k, value in child.result():
                results[k] = value
        except Exception as exc:  # noqa: BLE001 (the first failure is raised below)
            error = error or exc
    if error is not None:
        raise error
    return results


_TICKET = struct.Struct("=I")


def _tickets(n: int) -> int:
    """The read end of a pipe holding the item numbers 0 .. n-1 (one ``_TICKET`` each: a read of that size takes
    one whole, the kernel serialises readers) and closed for writing: a read returns b"" once all are taken."""
    read_fd, write_fd = os.pipe()
    try:
        data = b"".join(_TICKET.pack(k) for k in range(n))
        if len(data) > select.PIPE_BUF * 16:          # a pipe holds 64 KiB on Linux: never block on our own pipe
            raise FlexarmError(f"fork_map: {n} items are more than one pipe of tickets holds")
        os.write(write_fd, data)
    finally:
        os.close(write_fd)
    return read_fd
