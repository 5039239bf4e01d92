"""Optimal slews against the baselines; impossible requests; robust slews."""

import math

import numpy as np
import pytest

from model.errors import InfeasibleSlew
from model.scene import load_scene
from ocp.baselines import baselines
from ocp.slew import optimal_slew, rigid_minimum_time
from ocp.bands import verify_band
from ocp.verify import verify


def _residual(scene, signal, T, theta_T):
    return verify(scene, signal, T, theta_T).metrics.residual_amplitude


def test_impossible_request_raises_infeasible_slew_with_the_shortest_time():
    scene = load_scene("em-Ke0.2")
    with pytest.raises(InfeasibleSlew) as info:
        optimal_slew(scene, math.pi / 4, 0.3, 24.0, 10.0)
    assert info.value.shortest_time is not None and info.value.shortest_time > 0.3
    assert "shortest feasible time" in str(info.value)


def test_rigid_minimum_time_is_below_the_cycloidal_shortest():
    """The bang-bang-like rigid optimum beats the cycloidal profile's shortest feasible time."""
    from ocp.inverse import shortest_feasible_time
    scene = load_scene("em-Ke0.2")
    t_rigid = rigid_minimum_time(scene, math.pi / 4, 24.0, 10.0)
    t_cyc = shortest_feasible_time(scene, "cycloidal", math.pi / 4, 24.0, 10.0)
    assert 0.5 * t_cyc < t_rigid < t_cyc


def test_rigid_minimum_time_approaches_the_bang_bang_bound():
    """em-Ke0.2 at 24 V / 10 A is current-limited (the voltage stays below 24 V): the exact optimum is the
    bang-bang torque k_t i_max, T* = 2 sqrt(theta_T J_tot / (k_t i_max)) = 1.716 s (friction B = 0.0067 N m s
    adds 2e-5 s). The collocation (piecewise-linear voltage, current state) converges to it from above as 1/K:
    within 1 % at the default K = 400 (0.5 % measured; 3.6 % at K = 60)."""
    scene = load_scene("em-Ke0.2")
    m = scene.motor
    t_bang = 2 * math.sqrt(math.pi / 4 * scene.inertia_total / (m.gear_ratio * m.efficiency * m.K_m * 10.0))
    t_rigid = rigid_minimum_time(scene, math.pi / 4, 24.0, 10.0)
    assert t_bang <= t_rigid <= 1.01 * t_bang


def test_baselines_report_broken_limits():
    """At 2 s the cycloidal design needs 11.6 A > 10 A: computed, kept, and its re-simulation's limit verdict
    names the current. Every shaped baseline carries the drive-connected mode it is tuned to."""
    scene = load_scene("em-Ke0.2").with_model(modes=2)
    b = baselines(scene, math.pi / 4, 2.0, 24.0, 10.0)
    assert set(b) == {"rigid", "zv", "zvd", "ei", "mzv", "ei2"}
    assert b["rigid"].peak_current == pytest.approx(11.6, abs=0.05)
    limits = verify(scene, b["rigid"].signal, 2.0, math.pi / 4).limit_verdict(24.0, 10.0)
    assert not limits.within_limits and "imax" in limits.violations[0]
    from model.analysis import drive_modes
    from model.dynamics import build_model
    modes = drive_modes(build_model(scene))
    assert b["zvd"].tuning == {"shaper_frequency_hz": modes.natural_frequency_hz[0],
                               "shaper_damping": modes.damping_ratio[0]}


@pytest.mark.parametrize("name,theta_T,T,beats_zvd", [("em-Ke0.2", math.pi / 4, 2.2, False),
                                                       ("lab-link", math.pi / 2, 0.6, True)])
def test_optimal_residual_below_rigid_and_zvd_two_modes(name, theta_T, T, beats_zvd):
    """Coarse mesh (K = 60, two modes, no refinement). On em-Ke0.2 this coarse mesh beats the rigid design
    but not ZVD (the K >= 200 check is in the slow test)."""
    scene = load_scene(name).with_model(modes=2)
    res = optimal_slew(scene, theta_T, T, K=60, refine=False)
    b = baselines(scene, theta_T, T)
    r_opt = res.verification["same"].metrics.residual_amplitude
    assert r_opt < 0.2 * _residual(scene, b["rigid"].signal, T, theta_T)
    if beats_zvd:
        assert r_opt < _residual(scene, b["zvd"].signal, T, theta_T)


@pytest.mark.slow
@pytest.mark.parametrize("name,theta_T,T,vmax,imax", [("em-Ke0.2", math.pi / 4, 2.2, 24.0, 10.0),
                                                      ("lab-link", math.pi / 2, 0.6, 10.0, 1.0),
                                                      ("jsv-3m", math.pi / 6, 2.0, None, None)])
def test_optimal_slew_meets_the_issue_targets_on_the_hard_scenes(name, theta_T, T, vmax, imax):
    """The issue's targets with the defaults (Legendre, frequency-based K, verification refinement): re-simulated
    from the exported signal, at most 1 % of the rigid design's residual on the scene itself and 5 % on the
    high-fidelity scene (modes + 3, exact shortening), within the limits. Measured (BENCHMARKS.md, 2026-12-18,
    kink penalty 1e-7): 0.11 / 0.49 % (em-Ke0.2), 0.13 / 0.13 % (lab-link), 0.40 / 1.10 % (jsv-3m), so the 1 %/5 %
    bounds are the issue's, not loosened to the result."""
    scene = load_scene(name)
    res = optimal_slew(scene, theta_T, T, vmax, imax)
    assert res.within_limits
    assert res.residual_fraction("same") < 0.01
    assert res.residual_fraction("high_fidelity") < 0.05


@pytest.mark.slow
def test_robust_slew_beats_zvd_and_the_nominal_slew_over_the_stiffness_band():
    """One input shared by EI x 0.9 .. 1.1, checked at 41 evenly spaced EI of the band (most of them between the
    robust samples): its worst residual over the band is below ZVD's worst (ZVD tuned to the drive-connected mode;
    measured 3.6e-5 against 7.0e-5 m: flat across the band, where ZVD swings between its zeros and twice that), and
    away from the nominal EI it leaves less than the slew optimised on the nominal model alone at every point
    (fragile: 0.6 mm at the band's ends). Two modes and an algebraic current keep the test short (with one mode
    ZVD is exact); bench_slew.py runs the full scene."""
    scene = load_scene("em-Ke0.2").with_model(modes=2, inductance=False)
    theta_T, T = math.pi / 4, 2.2
    nominal = optimal_slew(scene, theta_T, T, K=60, refine=False, verify_result=False)
    robust = optimal_slew(scene, theta_T, T, refine=False, robust={"arm.EI": 0.1}, verify_result=False)
    zvd = baselines(scene, theta_T, T)["zvd"]
    band = {"arm.EI": (0.9 * scene.arm.EI, 1.1 * scene.arm.EI)}
    checks = [verify_band(scene, sig, T, theta_T, band, 41) for sig in (robust.signal, zvd.signal, nominal.signal)]
    r_rob, r_zvd, r_nom = (c.residual for c in checks)
    factors = checks[0].values[:, 0] / scene.arm.EI
    assert r_rob.max() < r_zvd.max()
    away = np.abs(factors - 1) > 0.02
    assert np.all(r_rob[away] < r_nom[away]), factors[away][r_rob[away] >= r_nom[away]]


@pytest.mark.slow
def test_a_robust_slew_over_the_payload_keeps_the_nominal_quiet():
    """A band of payload mass changes the inertia: on its heavier samples the hub still moves at T, and brakes
    through the motor afterwards. The robust objective counts each sample's residual (``residual_gramian``), so
    the shared input need not trade the nominal's residual against that motion: 41 payloads of 0..0.1 kg leave at
    most 5 % of the rigid cycloidal design's nominal residual (measured 0.3 % on the 3-mode scene; counting the
    whole mechanical energy at T left 22 %, at the nominal). One mode, an algebraic current, K = 40."""
    scene = load_scene("em-Ke0.2").with_model(modes=1, inductance=False)
    theta_T, T = math.pi / 4, 2.2
    robust = optimal_slew(scene, theta_T, T, 24.0, 10.0, K=40, refine=False, robust={"payload.mass": 0.1},
                          verify_result=False)
    rigid = baselines(scene, theta_T, T, 24.0, 10.0)["rigid"]
    check = verify_band(scene, robust.signal, T, theta_T, {"payload.mass": (0.0, 0.1)}, 41)
    assert check.worst <= 0.05 * _residual(scene, rigid.signal, T, theta_T), check.residual
    samples = robust.to_dict()["robust_samples"]          # the result says what it was optimised on
    masses = [v["payload.mass"] for v in samples["values"]]
    assert samples["modes"] == "nominal" and samples["count"] == len(masses) >= 9
    assert masses[0] == 0.0 and max(masses) == pytest.approx(0.1)


@pytest.mark.slow
def test_minimum_time_slew_is_shorter_than_the_cycloid_and_verified_quiet():
    """Free final time with the vibration energy at T driven to zero: shorter than the cycloidal profile's
    shortest feasible time, and re-simulated it leaves less residual than the rigid design at that longer time
    (one mode, algebraic current: the small case of the bench's em-Ke0.2 run)."""
    from ocp.inverse import shortest_feasible_time
    from ocp.slew import minimum_time_slew
    scene = load_scene("em-Ke0.2").with_model(modes=1, inductance=False)
    theta_T = math.pi / 4
    t_cyc = shortest_feasible_time(scene, "cycloidal", theta_T, 24.0, 10.0)
    mt = minimum_time_slew(scene, theta_T, 24.0, 10.0)
    assert mt.T < t_cyc
    v = verify(scene, mt.signal, mt.T, theta_T)
    assert v.peak_current <= 10.0 * 1.01 and v.peak_voltage <= 24.0 * (1 + 1e-9)
    assert abs(v.metrics.angle_error_T) < 1e-3
    rigid = baselines(scene, theta_T, t_cyc, 24.0, 10.0)["rigid"]
    assert v.metrics.residual_amplitude < _residual(scene, rigid.signal, t_cyc, theta_T)


def test_a_minimum_time_slew_at_the_current_limit_stays_within_it_on_re_simulation():
    """The NLP bounds the current at its collocation points and knots only; at the minimum time the current rides
    the limit, and between the points the re-simulated current reads higher (here 10.12 A at K = 40). The slew is
    then solved again with the NLP's bound lowered by the overshoot, so the verdicts (re-simulated, on the scene
    and the high-fidelity scene, tolerance LIMIT_RTOL) say within limits, and the note says what was done."""
    from ocp.slew import verified_minimum_time
    from ocp.verify import LIMIT_RTOL
    r = verified_minimum_time(load_scene("em-Ke0.2").with_model(modes=1), math.pi / 4, 24.0, 10.0, K=40)
    assert "current bound lowered" in r.note
    for verdict in r.verdicts.values():
        assert verdict.limits.within_limits and verdict.limits.peak_current <= 10.0 * (1 + LIMIT_RTOL)
    assert r.verified


@pytest.mark.slow
def test_a_robust_minimum_time_slew_is_the_shortest_that_leaves_its_residual_over_the_band():
    """A search over T of fixed-time robust slews: the result leaves at most residual_max on the scene's dense
    check of the band (41 points, where the samples are 11) and on the high-fidelity scene's, and at most 10 % more
    at 12 points of the band that the search never checked (between its points, where a sampled-only robustness
    breaks first), within the limits and verified; the search found a time within MINIMUM_TIME_RTOL below it
    unacceptable, and the time lies between the rigid-body bound and the EI-shaped bang-bang's (one mode, K = 40:
    the small case of the bench's; its high-fidelity scene's four modes, not its own, set T here: 2.05 s where the
    scene alone allowed 1.90 s)."""
    from ocp.slew import MINIMUM_TIME_RTOL, verified_minimum_time
    scene = load_scene("em-Ke0.2").with_model(modes=1)
    theta_T, band, residual_max = math.pi / 4, {"arm.EI": (67.5, 82.5)}, 1e-4
    r = verified_minimum_time(scene, theta_T, 24.0, 10.0, robust=band, residual_max=residual_max, K=40)
    mt = r.minimum_time
    assert mt["rigid_bound"] < r.T <= mt["ei_shaped_bang_bang"] * 1.25 ** 3
    assert r.band_check["same"].worst <= residual_max and r.band_check["same"].residual.size == 41
    assert r.band_check["high_fidelity"].worst <= residual_max
    between = verify_band(scene, r.signal, r.T, theta_T, band, points=14)   # k/13 = j/40 only at the ends
    assert between.worst <= residual_max * 1.1, between.residual
    shorter = [s for s in mt["search"] if not s["acceptable"] and s["T"] < r.T]
    assert shorter and r.T - max(s["T"] for s in shorter) <= MINIMUM_TIME_RTOL * r.T
    assert r.within_limits and r.verified
