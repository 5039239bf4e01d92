"""Batched simulation (model/batch.py): every case of a batch is as accurate as its own run, whatever the mix of
signals (sample grids, breakpoints) in the batch; a batch it cannot integrate is refused.

Accuracy criterion. CVODES keeps each step's local error within rtol |y| + atol (on the batch: in the RMS over
the stacked vector). The global error that leaves is measured, not bounded, so each case is compared with a
reference run at rtol 1e-11: its own single run's error there is what the study's rtol buys it. The batched
error may differ from that by the changed step sequence, in either direction (measured: 0.3-2.8x on the mixed
batch below, 0.1-1.2x on the benchmark scene); it must stay within SPREAD x the single run's error, or rtol x
the signal's peak where the single run happens to be far more accurate than its tolerance asks. Then the
batched and the single result differ by at most (1 + SPREAD) x that."""

import math

import numpy as np
import pytest

from model.batch import simulate_batch
from model.compiled import compiler
from model.dynamics import build_model
from model.errors import InputError, SimulationFailed
from model.scene import load_scene
from model.simulate import DriveSignal, simulate
from ocp.inverse import rigid_design
from ocp.profiles import make_profile

RTOL, ATOL = 1e-6, 1e-8
SPREAD = 4.0
SIGNALS = ("tip_deflection", "theta", "current")


def small_scene(EI: float):
    """The default scene, 1 mode, linear: a batch of it integrates in a fraction of a second uncompiled."""
    return load_scene("em-cantilever").replace("model.modes", 1).replace("model.shortening", "none") \
        .replace("arm.EI", EI)


def design(scene, T: float) -> DriveSignal:
    return rigid_design(scene, make_profile("cycloidal", math.radians(30), T)).signal


def check_as_accurate_as_alone(models, signals, t_end, **kw):
    """Each batched case against its own run and a tight reference (the module docstring's criterion)."""
    t_out = np.linspace(0, t_end, int(round(t_end / 2e-3)) + 1)
    opts = dict(t_out=t_out, rtol=RTOL, atol=ATOL, method="adams", **kw)
    batch = simulate_batch(models, signals, t_end, **opts)
    for model, signal, got in zip(models, signals, batch):
        alone = simulate(model, signal, t_end, **opts)
        ref = simulate(model, signal, t_end, **{**opts, "rtol": 1e-11, "atol": 1e-13, "method": "cvodes"})
        assert got.success and np.array_equal(got.t, alone.t)
        assert got.output_names == alone.output_names and got.y.shape == alone.y.shape
        for name in SIGNALS:
            err_batch, err_alone = (np.max(np.abs(tr[name] - ref[name])) for tr in (got, alone))
            floor = RTOL * np.max(np.abs(ref[name]))
            assert err_batch <= SPREAD * max(err_alone, floor), (name, err_batch, err_alone, floor)
            assert np.max(np.abs(got[name] - alone[name])) <= (1 + SPREAD) * max(err_alone, floor)
    return batch


def test_batch_of_different_slews_matches_each_case_alone():
    """Slew times 1.0, 0.8, 1.0, 1.2 s: three sample grids (the two 1.0 s designs share one lookup, out of case
    order) and three breakpoints (the integrator restarts at all of them), EI 60..90."""
    scenes = [small_scene(EI) for EI in (60.0, 70.0, 80.0, 90.0)]
    signals = [design(s, T) for s, T in zip(scenes, (1.0, 0.8, 1.0, 1.2))]
    batch = check_as_accurate_as_alone([build_model(s) for s in scenes], signals, 2.0)
    assert batch[0].stats["segments"] == 4 and batch[0].stats["batch_size"] == 4


@pytest.mark.slow
@pytest.mark.skipif(compiler() is None, reason="no C compiler for the compiled right-hand side")
def test_batch_of_the_benchmark_scene_is_as_accurate_as_alone():
    """The issue's scene (2 modes, NL4, 8 s, compiled right-hand side), EI 60..90, payload 0."""
    base = load_scene("em-cantilever").replace("model.modes", 2)
    scenes = [base.replace("arm.EI", EI) for EI in np.linspace(60.0, 90.0, 8)]
    signals = [rigid_design(s, make_profile("cycloidal", math.radians(45), 4.0)).signal for s in scenes]
    check_as_accurate_as_alone([build_model(s) for s in scenes], signals, 8.0, compiled=True)


def test_batch_refuses_mixed_structures_and_zoh_signals():
    a, b = small_scene(70.0), small_scene(70.0).replace("payload.mass", 0.1)   # payload: other mode shapes
    signal = design(a, 1.0)
    with pytest.raises(InputError, match="one model structure"):
        simulate_batch([build_model(a), build_model(b)], [signal, signal], 2.0)
    zoh = DriveSignal(signal.t, signal.values, hold="zoh", names=signal.names)
    with pytest.raises(InputError, match="linear-hold"):
        simulate_batch([build_model(a)] * 2, [signal, zoh], 2.0)


def test_a_failing_case_fails_its_batch():
    """A drive of 1e300 V is rejected by CVODES at once (CV_ILL_INPUT): the whole batch fails, naming the segment."""
    scene = small_scene(70.0)
    signal = design(scene, 1.0)
    huge = DriveSignal(signal.t, signal.values * 1e300, signal.hold, signal.names)
    with pytest.raises(SimulationFailed, match=r"batch of 2: integrator failed in \[0, 1\] s: .*CV_ILL_INPUT"):
        simulate_batch([build_model(scene)] * 2, [signal, huge], 2.0, rtol=RTOL, atol=ATOL, method="adams")
