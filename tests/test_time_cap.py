"""fatrop's wall-time cap (ocp.collocation.call_with_time_cap): a result, None at the cap or when the forked child
dies, no zombie left, and the same inside a daemonic process (a Dask worker); the slew falls back to Ipopt and
says why."""

import faulthandler
import math
import multiprocessing
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from model.errors import SolverFailed
from model.scene import load_scene
from ocp import collocation
from ocp.collocation import call_with_time_cap
from ocp.slew import optimal_slew

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads children from /proc (Linux)")


def segfault():
    """Die of SIGSEGV (pytest's faulthandler, inherited by the fork, would print a traceback first)."""
    faulthandler.disable()
    os.kill(os.getpid(), signal.SIGSEGV)


def children() -> list[int]:
    """Pids of this process's children, zombies included (field 4 of /proc/<pid>/stat is the parent's pid)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == os.getpid():
            out.append(int(stat.parent.name))
    return out


def test_the_result_comes_back_and_an_exception_is_raised_again():
    before = children()
    big = np.arange(200_000.0)        # 1.6 MB: more than a pipe holds, read while the child writes
    assert np.array_equal(call_with_time_cap(lambda: big * 2, 30.0), big * 2)
    with pytest.raises(ZeroDivisionError):
        call_with_time_cap(lambda: 1 / 0, 30.0)
    # an exception that does not unpickle (its __init__ takes other arguments than its args) comes back named
    with pytest.raises(RuntimeError, match=r"^SolverFailed: x \(status Maximum_Iterations_Exceeded"):
        call_with_time_cap(lambda: (_ for _ in ()).throw(SolverFailed("x", "Maximum_Iterations_Exceeded", 3)), 30.0)
    assert children() == before


@pytest.mark.parametrize("die, reason", [(segfault, "died (signal 11)"),
                                         (lambda: os._exit(3), "died (exit status 3)")])
def test_a_child_that_dies_gives_none_and_the_reason(die, reason):
    before, why = children(), []
    assert call_with_time_cap(die, 30.0, on_stop=why.append) is None
    assert why == [reason] and children() == before


def test_a_capped_child_is_killed_at_the_cap():
    before, why = children(), []
    start = time.perf_counter()
    assert call_with_time_cap(lambda: time.sleep(60), 0.5, on_stop=why.append) is None
    # slack: a fork, a SIGKILL and a waitpid take milliseconds; 1 s covers a loaded 2-core machine
    assert time.perf_counter() - start < 0.5 + 1.0
    assert why == ["was stopped at the 0.5 s time cap"] and children() == before


def _in_daemon(queue):
    """Run in a daemonic process: the result, a capped child, a dying child, and whether any child was left."""
    why = []
    out = [call_with_time_cap(lambda: 42, 30.0), call_with_time_cap(lambda: time.sleep(60), 0.3, on_stop=why.append),
           call_with_time_cap(lambda: os.kill(os.getpid(), signal.SIGKILL), 30.0, on_stop=why.append)]
    queue.put((out, why, children()))


def test_works_inside_a_daemonic_process():
    """multiprocessing refuses children to a daemonic process (a Dask worker): the cap must not need it."""
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_in_daemon, args=(queue,), daemon=True)
    proc.start()
    out, why, left = queue.get(timeout=60)
    proc.join(10)
    assert proc.exitcode == 0
    assert out == [42, None, None] and left == []
    assert why == ["was stopped at the 0.3 s time cap", "died (signal 9)"]


# a 1-mode 3 s slew at K = 40: one fatrop / Ipopt solve takes a fraction of a second
SCENE = load_scene("em-Ke0.2").replace("model.modes", 1)
SLEW = dict(theta_T=math.pi / 4, T=3.0, vmax=24.0, imax=10.0, K=40, verify_result=False, compiled=False)


def test_a_dying_fatrop_falls_back_to_ipopt_with_a_note(monkeypatch):
    run, parent = collocation._run, os.getpid()

    def dies_in_the_child(S, args):      # fatrop's solve runs in the forked child: crash it there
        if os.getpid() != parent:
            segfault()
        return run(S, args)

    monkeypatch.setattr(collocation, "_run", dies_in_the_child)
    res = optimal_slew(SCENE, **SLEW, solver="fatrop", fatrop_time_cap=60.0)
    assert res.solver == "ipopt" and res.status == "Solve_Succeeded"
    assert "fatrop's process died (signal 11); solved by Ipopt instead" in res.note


def test_a_capped_fatrop_falls_back_to_ipopt_with_a_note():
    res = optimal_slew(SCENE, **SLEW, solver="fatrop", fatrop_time_cap=1e-3)
    assert res.solver == "ipopt" and res.status == "Solve_Succeeded"
    assert "fatrop's process was stopped at the 0.001 s time cap; solved by Ipopt instead" in res.note
