"""ocp.parallel: forked jobs return what the serial calls return, in order; failures and cancellation are clean."""

import glob
import os
import time

import pytest

from ocp import parallel
from ocp.parallel import Forked, default_workers, fork_map


def _children() -> set[int]:
    """This process's child pids (zombies included: a child not reaped is still listed)."""
    return {int(p) for f in glob.glob(f"/proc/{os.getpid()}/task/*/children") for p in open(f).read().split()}


def test_fork_map_returns_the_serial_results_in_order_from_child_processes():
    parent = os.getpid()
    out = fork_map(lambda k: (k * k, os.getpid() != parent), range(7), workers=2)
    assert [v for v, _ in out] == [k * k for k in range(7)]
    assert all(in_child for _, in_child in out)
    assert fork_map(lambda k: k + 1, [41], workers=2) == [42]          # one item: no fork
    assert fork_map(lambda k: k, [], workers=2) == []


def test_fork_map_gives_the_next_item_to_whichever_child_is_free():
    """A long item does not hold back the items behind it: while one child sleeps through item 0, the other takes
    all the rest (striding items over the children would have left items 2 and 4 to the sleeper)."""
    out = fork_map(lambda k: (time.sleep(1.5) if k == 0 else None, os.getpid())[1], range(5), workers=2)
    assert out[0] not in out[1:] and len(set(out[1:])) == 1


def test_a_failure_in_a_child_is_raised_in_the_parent_after_every_child_is_reaped():
    before = _children()
    with pytest.raises(ZeroDivisionError):
        fork_map(lambda k: 1 / k, [1, 0, 2], workers=2)

    class Odd(Exception):
        pass

    def odd(k):
        raise Odd("not picklable by type")
    with pytest.raises(RuntimeError, match="Odd: not picklable by type"):
        fork_map(odd, [1, 2], workers=2)
    assert _children() <= before                    # no zombie is left behind


def test_a_forked_job_runs_beside_the_parent_and_leaves_it_a_core():
    job = Forked(lambda: (os.getpid(), default_workers(), sum(range(1000))))
    pid, workers, total = job.result()
    assert pid != os.getpid() and total == 499500
    assert workers == max(1, default_workers() - 1) and parallel._RESERVED == 0


def test_a_cancelled_job_is_stopped_and_reaped():
    before = _children()
    job = Forked(lambda: __import__("time").sleep(60))
    assert len(_children() - before) == 1
    job.cancel()
    with pytest.raises(RuntimeError, match="cancelled"):
        job.result()
    assert _children() <= before


def test_a_forked_map_is_shared_by_the_parent_that_joins_in():
    """Begun in one child; the parent, joining in after its own work, takes the items the child has not taken
    (here all after the child's first, which sleeps), and the results come back in order."""
    parent = os.getpid()
    job = parallel.ForkedMap(lambda k: (time.sleep(1.0) if k == 0 else None, k * k, os.getpid())[1:], range(5))
    time.sleep(0.3)                                      # the child has taken item 0
    out = job.result()
    assert [v for v, _ in out] == [k * k for k in range(5)]
    assert out[0][1] != parent and all(pid == parent for _, pid in out[1:])


def test_a_forked_map_raises_a_failure_after_reaping_and_can_be_cancelled():
    before = _children()
    with pytest.raises(ZeroDivisionError):
        parallel.ForkedMap(lambda k: 1 / k, [1, 0, 2]).result()
    job = parallel.ForkedMap(lambda k: time.sleep(60), [1, 2])
    job.cancel()
    assert _children() <= before
