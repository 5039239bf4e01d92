"""Every design is judged against its request: signed slews go the right way, the verdict (angle at T and at rest,
limits on the re-simulated signals, solver status) fails what was not asked for, and says why."""

import math

import numpy as np
import pytest

from model.errors import InputError
from model.scene import load_scene
from model.simulate import DriveSignal
from ocp.inverse import rigid_design
from ocp.profiles import make_profile
from ocp.baselines import baselines
from ocp.slew import minimum_time_slew, optimal_slew
from ocp.verify import ANGLE_RTOL, LIMIT_RTOL, verify

THETA, T = -math.pi / 4, 3.0      # a negative slew, the case that went the wrong way


@pytest.fixture(scope="module")
def one_mode():
    return load_scene("em-Ke0.2").with_model(modes=1)


@pytest.fixture(scope="module")
def slews(one_mode):
    """The optimal slew of -45 deg and of +45 deg (coarse mesh: the sign is the point here)."""
    kw = dict(vmax=24.0, imax=10.0, K=40, refine=False)
    return optimal_slew(one_mode, THETA, T, **kw), optimal_slew(one_mode, -THETA, T, **kw)


def test_negative_optimal_slew_goes_the_right_way_and_passes_its_verdict(slews):
    neg, _ = slews
    for which, v in neg.verification.items():
        assert v.metrics.theta_rest == pytest.approx(THETA, abs=ANGLE_RTOL * abs(THETA)), which
        assert abs(v.metrics.angle_error_T) < 0.05 * abs(THETA), which
    assert neg.verified, neg.verdict_failure


def test_negative_optimal_slew_is_the_mirror_image_of_the_positive_one(slews):
    """Physical fact: with the arm attached radially (eta = 0) the dynamics are odd in (theta, q, V): the slew of
    -theta_T is the mirror of the slew of +theta_T. Both NLPs converge to 1e-8; their inputs agree to 1e-6 of the
    peak voltage (a different, larger difference would mean the sign enters somewhere it should not)."""
    neg, pos = slews
    peak = np.max(np.abs(pos.signal.values))
    np.testing.assert_allclose(neg.signal.values, -pos.signal.values, rtol=0, atol=1e-6 * peak)
    assert neg.verification["same"].metrics.residual_amplitude == pytest.approx(
        pos.verification["same"].metrics.residual_amplitude, rel=1e-3, abs=1e-9)


def test_verdict_fails_a_slew_that_goes_the_wrong_way(slews, one_mode):
    """The +45 deg input checked against a -45 deg request: the hub rests 1.57 rad from theta_T."""
    _, pos = slews
    verdict = verify(one_mode, pos.signal, T, THETA).verdict(24.0, 10.0)
    assert not verdict.ok
    assert verdict.rest_angle_error == pytest.approx(-2 * THETA, rel=1e-4)
    assert any("angle at T misses" in f for f in verdict.failures)
    assert any("comes to rest" in f for f in verdict.failures)


def test_negative_rigid_and_shaped_designs_rest_at_theta_T(one_mode):
    """Spec §9 property 2: the rigid design's voltage brings the hub to rest at theta_T exactly, whatever the sign;
    the shaped ones too (the impulses sum to 1). Exactly up to the 1 ms linear sampling's quadrature error of the
    input voltage: ~1e-7 rad for the cycloid, ~3e-6 rad for the shaped cycloids (their voltage has more kinks
    between samples), both far inside the verdict's 7.9e-5 rad."""
    for name, b in baselines(one_mode, THETA, T, 24.0, 10.0).items():
        v = verify(one_mode, b.signal, T, THETA)
        assert v.metrics.theta_rest == pytest.approx(THETA, abs=1e-6 if name == "rigid" else 1e-5), name
        verdict = v.verdict(24.0, 10.0)
        assert verdict.ok, (name, verdict.failures)


def test_negative_minimum_time_slew_matches_the_positive_one(one_mode):
    """Mirror symmetry again: the shortest time does not depend on the sign (to the NLP tolerance) and the
    re-simulated hub rests at the signed target (exactly: the rest row fixes the input's integral). At K = 60 this
    coarse mesh leaves 0.3 mm of residual, and the hub at T is 2.5e-4 rad off within its swing; the sign and the
    rest angle are what this test is about."""
    scene = one_mode.with_model(inductance=False)
    neg = minimum_time_slew(scene, THETA, 24.0, 10.0, K=60)
    pos = minimum_time_slew(scene, -THETA, 24.0, 10.0, K=60)
    assert neg.T == pytest.approx(pos.T, rel=1e-6)
    v = verify(scene, neg.signal, neg.T, THETA)
    assert v.metrics.theta_rest == pytest.approx(THETA, abs=ANGLE_RTOL * abs(THETA))
    assert abs(v.metrics.angle_error_T) < 1e-2 * abs(THETA)


def test_negative_robust_slew_rests_at_theta_T_at_every_sample(one_mode):
    scene = one_mode.with_model(inductance=False)
    res = optimal_slew(scene, THETA, T, 24.0, 10.0, K=40, refine=False, robust={"arm.EI": 0.1}, verify_result=False)
    assert res.robust_modes == "own" and res.robust_samples[0] == {"arm.EI": scene.arm.EI}   # EI: a parameter
    for factor in (0.9, 1.0, 1.1):
        v = verify(scene.replace("arm.EI", scene.arm.EI * factor), res.signal, T, THETA)
        assert v.metrics.theta_rest == pytest.approx(THETA, abs=ANGLE_RTOL * abs(THETA)), factor


def test_limit_verdict_is_on_the_re_simulated_signals_with_one_tolerance(one_mode):
    """The cycloid of 45 deg in 2 s asks 11.6 A of a 10 A drive: the re-simulated current breaks imax, named; the
    same design against 12 A passes; a limit just below the re-simulated peak (by more than LIMIT_RTOL) fails."""
    design = rigid_design(one_mode, make_profile("cycloidal", THETA, 2.0))
    v = verify(one_mode, design.signal, 2.0, THETA)
    broken = v.limit_verdict(24.0, 10.0)
    assert not broken.within_limits and broken.violations and "imax 10 A" in broken.violations[0]
    assert v.limit_verdict(24.0, 12.0).within_limits
    peak = v.peak_current
    assert v.limit_verdict(None, peak * (1 - 2 * LIMIT_RTOL)).within_limits is False
    assert v.limit_verdict(None, peak * (1 - 0.5 * LIMIT_RTOL)).within_limits is True
    assert not v.verdict(24.0, 10.0).ok


def test_a_current_limit_on_a_torque_drive_is_an_error():
    scene = load_scene("jsv-3m")
    with pytest.raises(InputError, match="imax"):
        optimal_slew(scene, math.pi / 6, 2.0, vmax=None, imax=5.0)
    design = rigid_design(scene, make_profile("cycloidal", math.pi / 6, 2.0))
    with pytest.raises(InputError, match="imax"):
        verify(scene.with_model(modes=1), design.signal, 2.0, math.pi / 6).limit_verdict(None, 5.0)


def test_an_unconverged_solver_fails_the_verdict(one_mode):
    design = rigid_design(one_mode, make_profile("cycloidal", THETA, T))
    v = verify(one_mode, design.signal, T, THETA)
    assert v.verdict(solver_status="Solve_Succeeded").ok
    verdict = v.verdict(solver_status="Solved_To_Acceptable_Level")
    assert not verdict.ok and "did not converge" in verdict.reason


def test_a_torque_drive_that_keeps_spinning_fails_its_rest_check():
    """Torque drive without friction: a torque whose integral is not zero leaves angular momentum, the hub drifts
    after T; the verdict names the drift."""
    scene = load_scene("jsv-1m").with_model(modes=1)
    T_slew = 2.0
    design = rigid_design(scene, make_profile("cycloidal", math.pi / 6, T_slew))
    t, tau = design.signal.t, design.signal.values[:, 0]
    leftover = DriveSignal(t, tau + 0.01 * np.max(np.abs(tau)) * (t < T_slew), names=("torque",))
    verdict = verify(scene, leftover, T_slew, math.pi / 6).verdict()
    assert not verdict.ok and "drifts" in verdict.reason
    assert verify(scene, design.signal, T_slew, math.pi / 6).verdict().ok
