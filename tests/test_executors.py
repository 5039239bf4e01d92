"""The executors (ocp.executors) run what they are given: chunks, a chunk runner and a row sink. No study is
needed: the chunks here are tuples of integers and a row is {"id": i, ...}. Fast (two pools of spawned processes
that import only this file and ocp.executors: under a second)."""

import os
from dataclasses import dataclass

from ocp.executors import run_processes, run_serial


@dataclass(frozen=True)
class Chunk:
    """The chunk protocol of ocp.executors: ``split`` (one chunk a case) and ``failed_rows``."""

    ids: tuple

    def split(self) -> list["Chunk"]:
        return [Chunk((i,)) for i in self.ids]

    def failed_rows(self, reason: str) -> list[dict]:
        return [{"id": i, "status": "failed", "message": reason} for i in self.ids]


def squares(chunk: Chunk):
    for i in chunk.ids:
        yield {"id": i, "status": "ok", "value": i * i}


def dies_on_3(chunk: Chunk):
    """A chunk runner whose case 3 kills its worker process (as a segfault would)."""
    if 3 in chunk.ids:
        os._exit(1)
    return squares(chunk)


def test_serial_reports_each_row_as_the_runner_yields_it():
    rows = []
    run_serial([Chunk((1, 2)), Chunk((3,))], squares, rows.append)
    assert rows == [{"id": i, "status": "ok", "value": i * i} for i in (1, 2, 3)]


def test_processes_retry_case_by_case_and_fail_only_what_cannot_run():
    """The pool breaks on the chunk holding case 3; the retry runs one case a chunk in a fresh pool, where case 3
    kills its worker again and is recorded failed. Cases still queued behind it in that pool may fail with it
    (the pool is broken for them too), so only case 3's failure and every case's one row are asserted."""
    rows = []
    run_processes([Chunk((1, 2, 3)), Chunk((4, 5))], dies_on_3, 1, rows.append)
    assert sorted(r["id"] for r in rows) == [1, 2, 3, 4, 5]
    by_id = {r["id"]: r for r in rows}
    assert by_id[3]["status"] == "failed" and by_id[3]["message"].startswith("worker process failed")
    assert all(r["value"] == r["id"] ** 2 for r in rows if r["status"] == "ok")
