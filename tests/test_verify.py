"""Verification and residual metrics (spec §10.3): synthetic signals with known answers, and the em-Ke0.2 slew."""

import math

import numpy as np
import pytest

from model.analysis import coupled_frequencies, drive_modes
from model.compiled import compiler
from model.dynamics import build_model
from model.scene import load_scene
from model.simulate import Trajectory
from ocp.inverse import rigid_design
from ocp.profiles import make_profile
from ocp.spectra import spectrum, zero_crossing_frequency
from ocp.verify import residual_metrics, verify

T, THETA_T = 4.0, math.pi / 4


def synthetic(t, theta, tip, current=None) -> Trajectory:
    """A hand-made Trajectory with states (theta, theta_dot) and outputs tip_deflection (, current)."""
    outputs = [tip] + ([] if current is None else [current])
    names = ("tip_deflection",) + (() if current is None else ("current",))
    return Trajectory(t, np.column_stack([theta, np.gradient(theta, t)]), np.column_stack(outputs),
                      np.zeros((t.size, 1)), ("theta", "theta_dot"), names, ("voltage",), True, "ok")


def test_residual_metrics_recover_a_known_sinusoid():
    """tip = A sin(2 pi f t): half peak-to-peak A, FFT and zero-crossing frequencies f within the 1/T resolution;
    the current's offset and trend are removed before its spectrum is searched."""
    A, f, fc, eps = 2e-3, 3.3, 5.7, 1e-4
    t = np.linspace(0.0, 2 * T, 8001)
    theta = THETA_T * np.minimum(t / T, 1.0) + eps * np.sin(2 * np.pi * f * t)
    tip = A * np.sin(2 * np.pi * f * t)
    current = 2.0 + 0.5 * t + 0.01 * np.sin(2 * np.pi * fc * t)
    m = residual_metrics(synthetic(t, theta, tip, current), T, THETA_T)
    assert m.residual_amplitude == pytest.approx(A, rel=1e-4)
    assert abs(m.residual_frequency_hz - f) < 1 / T
    assert abs(m.residual_frequency_zc_hz - f) < 1e-2   # biased a little by the mean of a non-integer period count
    assert abs(m.current_residual_frequency_hz - fc) < 1 / T
    assert m.peak_tip_deflection == pytest.approx(A, rel=1e-4)
    assert m.angle_error_T == pytest.approx(eps * math.sin(2 * math.pi * f * T), abs=1e-12)
    assert m.final_angle_error == pytest.approx(eps * math.sin(2 * math.pi * f * 2 * T), abs=1e-12)
    assert m.theta_rest is None   # no scene: no motor to evaluate it with


def test_spectrum_peak_has_the_sinusoid_amplitude():
    t = np.linspace(T, 2 * T, 4001)
    f, amp = spectrum(t, 0.3 * np.cos(2 * np.pi * 7.25 * t) + 1.0, detrend="constant")
    k = np.argmax(amp)
    assert abs(f[k] - 7.25) < 1 / T and amp[k] == pytest.approx(0.3, rel=0.02)


def test_zero_crossing_frequency_of_a_sinusoid():
    t = np.linspace(0, 3, 30001)
    assert zero_crossing_frequency(t, np.sin(2 * np.pi * 2.2 * t + 0.3) + 5.0) == pytest.approx(2.2, rel=1e-4)


def test_no_residual_has_no_frequency():
    t = np.linspace(0.0, 2 * T, 801)
    m = residual_metrics(synthetic(t, THETA_T * np.minimum(t / T, 1.0), np.zeros_like(t)), T, THETA_T)
    assert m.residual_amplitude == 0.0 and m.residual_frequency_hz is None and m.residual_frequency_zc_hz is None


@pytest.fixture(scope="module")
def em_runs():
    """pi/4 in 4 s on em-Ke0.2 (root spring K_e = 0.2): the rigid design verified on the flexible and rigid models."""
    scene = load_scene("em-Ke0.2")
    design = rigid_design(scene, make_profile("cycloidal", THETA_T, T))
    return (scene, design, verify(scene, design.signal, T, THETA_T),
            verify(scene.with_model(rigid=True), design.signal, T, THETA_T, rtol=1e-10, atol=1e-12))


def test_current_spectrum_shows_the_tip_vibration_frequency(em_runs):
    """The electromechanical paper's claim: the armature current's dominant residual frequency equals the tip
    deflection's, and both are the frequency the arm rings with after the slew: the first mode of the
    drive-connected linearisation at rest (motor short-circuited through R_a), not the free-hub one.

    Tolerances follow the estimators, not the 1/T = 0.25 Hz FFT bin: the Hann-windowed, zero-padded, parabolically
    interpolated peak of a 32-period sinusoid is biased by far less than 1e-3 bins (measured 3e-6 Hz), so 1e-4 Hz;
    that separates the drive-connected frequency from the free-hub one (3e-3 Hz apart here). The zero-crossing
    estimate counts half periods over the window, about 32 periods of a decaying mode: 1e-2 Hz (measured 5e-3)."""
    scene, _, flex, _ = em_runs
    m = flex.metrics
    assert abs(m.current_residual_frequency_hz - m.residual_frequency_hz) < 1e-4
    model = build_model(scene)
    f_ring = drive_modes(model).frequency_hz[0]
    assert abs(m.residual_frequency_hz - f_ring) < 1e-4
    assert abs(m.residual_frequency_hz - coupled_frequencies(model)[0] / (2 * math.pi)) > 5e-4
    assert abs(m.residual_frequency_zc_hz - m.residual_frequency_hz) < 1e-2


def test_flexible_model_does_not_end_at_target_but_rigid_does(em_runs):
    """The rigid design leaves the flexible arm ringing: the hub angle oscillates about its rest angle by far
    more than the rigid model's 1e-6 rad tracking, and the tip keeps vibrating."""
    _, _, flex, rigid = em_runs
    window = flex.trajectory.t >= T
    hub_error = np.max(np.abs(flex.trajectory["theta"][window] - THETA_T))
    rigid_error = np.max(np.abs(rigid.trajectory["theta"][rigid.trajectory.t >= T] - THETA_T))
    assert hub_error > 1e-4 and hub_error > 100 * rigid_error
    assert np.max(np.abs(flex.trajectory["theta_dot"][window])) > 1e-3
    assert flex.metrics.residual_amplitude > 1e-4
    assert rigid.metrics.residual_amplitude == 0.0 and rigid.metrics.residual_frequency_hz is None


def test_rest_angle_is_unchanged_by_flexibility(em_runs):
    """Spec §9 property 2: theta_rest = theta + (H + k_t L_a i / R_a) / (B + k_t k_e / R_a) is constant once the
    drive is off, equal for the flexible and rigid models, and equal to int V dt / (k_e + R_a B / k_t) of the
    applied signal (exact trapezoid sum of a linear hold), which for the inverse-dynamics voltage is theta_T."""
    scene, design, flex, rigid = em_runs
    m = scene.motor
    expected = (np.trapezoid(design.signal.values[:, 0], design.signal.t)
                / (m.emf_constant + m.R_a * m.B / m.torque_constant))
    assert expected == pytest.approx(THETA_T, abs=1e-7)
    assert flex.metrics.theta_rest_spread < 1e-9
    assert flex.metrics.theta_rest == pytest.approx(rigid.metrics.theta_rest, abs=1e-8)
    assert flex.metrics.theta_rest == pytest.approx(expected, abs=1e-7)


def test_verification_peaks_include_the_input_samples(em_runs):
    _, design, flex, rigid = em_runs
    assert flex.peak_voltage == pytest.approx(design.peak_voltage, rel=1e-6)
    assert rigid.peak_current == pytest.approx(design.peak_current, rel=1e-6)
    assert rigid.peak_torque == pytest.approx(design.peak_torque, rel=1e-6)
    assert flex.to_dict()["residual_frequency_hz"] == flex.metrics.residual_frequency_hz


def test_a_trajectory_that_stops_before_T_has_no_residual_window():
    """A failed or stopped run ends with one clear error, not an exception from inside scipy."""
    import numpy as np
    from model.errors import SimulationFailed
    from model.simulate import Trajectory
    from ocp.verify import residual_metrics
    t = np.linspace(0.0, 1.0, 11)
    traj = Trajectory(t, np.zeros((11, 2)), np.zeros((11, 0)), np.zeros((11, 1)), ("theta", "theta_dot"), (),
                      ("torque",), False, "integrator failed at t = 1")
    with pytest.raises(SimulationFailed, match="before the slew time"):
        residual_metrics(traj, 2.0, 0.5)


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_compile_band_ahead_compiles_what_verify_band_then_loads(tmp_path, monkeypatch):
    """``ocp.bands.compile_band_ahead`` leaves in the cache what ``verify_band``'s compiled batches load (11 points:
    compiled, ``compile_mode``), so the band check after it compiles nothing (a build would raise)."""
    import sys
    from ocp.bands import compile_band_ahead, verify_band
    monkeypatch.setenv("FLEXARM_CACHE", str(tmp_path))
    scene = load_scene("em-Ke0.2").with_model(modes=1, shortening="none")     # LIN, 1 mode: compiles in < 1 s
    compile_band_ahead(scene, 11)

    def no_build(*args):
        raise AssertionError("verify_band compiled a library that compile_band_ahead did not")
    monkeypatch.setattr(sys.modules["model.compiled"], "_build", no_build)
    signal = rigid_design(scene, make_profile("cycloidal", math.pi / 8, 0.5)).signal
    check = verify_band(scene, signal, 0.5, math.pi / 8, {"arm.EI": (0.9 * scene.arm.EI, 1.1 * scene.arm.EI)}, 11)
    assert np.all(np.isfinite(check.residual))


def test_the_band_check_in_pieces_is_the_whole_check(monkeypatch):
    """``check_band`` simulates its points in pieces over both cores; put together in order they are the checks
    ``verify_band`` makes in one piece, over two fields with random points (on fewer points than the defaults, so
    that the pieces are uneven). Not to the bit: a piece batches a point with other points than the whole check
    does (the payload axis' nominal point joins the EI axis' batch there), and a batch's error is of the order of
    its integration tolerance (rtol 1e-8: observed 1e-7 relative on the residual, the oscillation's phase error
    over 2T); 1e-5 keeps clear of that while a point out of place is off by O(1)."""
    from ocp import slew_result
    from ocp.bands import verify_band
    monkeypatch.setattr(slew_result, "BAND_POINTS", 5)
    monkeypatch.setattr(slew_result, "BAND_RANDOM_POINTS", 6)
    monkeypatch.setattr(slew_result, "HIFI_BAND_POINTS", 1)
    scene = load_scene("em-Ke0.2").with_model(modes=1)
    T, theta_T = 0.5, math.pi / 8
    band = {"arm.EI": (0.9 * scene.arm.EI, 1.1 * scene.arm.EI), "payload.mass": (0.0, 0.02)}
    signal = rigid_design(scene, make_profile("cycloidal", theta_T, T)).signal
    checks = slew_result.check_band(scene, signal, T, theta_T, band)
    wholes = {"same": verify_band(scene, signal, T, theta_T, band, 5, 6),
              "high_fidelity": verify_band(scene, signal, T, theta_T, band, 1, 1, high_fidelity_check=True)}
    for kind, whole in wholes.items():
        assert checks[kind].which == kind and checks[kind].residual.size == whole.residual.size
        np.testing.assert_array_equal(checks[kind].values, whole.values)
        np.testing.assert_allclose(checks[kind].residual, whole.residual, rtol=1e-5, atol=0)


def test_an_insensitivity_curve_sees_every_design_at_the_nominal():
    """EI over 0.64..1.44 at 11 evenly spaced points steps by 0.08 and passes 1.0 by, so the curve's width (the run
    of points below the level around the one nearest the nominal) judged a design at EI x 0.96 or 1.04. The
    nominal is now one of the curve's values: at it the residual is verify's own (the same simulation, to the
    integrator's tolerance, or the verification's number itself when given), a grid that holds the nominal gets no
    extra point, and a band without it none. 1e-5: a point batched with other points than before differs by the
    integration's error (observed 1e-7 relative, test_the_band_check_in_pieces_is_the_whole_check)."""
    from ocp.bands import curve_values, insensitivity_curve, insensitivity_residual
    scene = load_scene("em-Ke0.2").with_model(modes=1)
    EI = scene.arm.EI
    values = curve_values(scene, "arm.EI", 0.64 * EI, 1.44 * EI, 11)
    assert values.size == 12 and np.count_nonzero(values == EI) == 1 and np.all(np.diff(values) > 0)
    assert curve_values(scene, "arm.EI", 0.9 * EI, 1.1 * EI, 11).size == 11
    assert curve_values(scene, "arm.EI", 1.1 * EI, 1.3 * EI, 5).size == 5
    T, theta_T = 0.5, math.pi / 8
    signal = rigid_design(scene, make_profile("cycloidal", theta_T, T)).signal
    residual = insensitivity_residual(scene, signal, T, theta_T, points=11)
    nominal = verify(scene, signal, T, theta_T).metrics.residual_amplitude
    assert residual[np.flatnonzero(values == EI)[0]] == pytest.approx(nominal, rel=1e-4)
    curve = insensitivity_curve(scene, {"rigid": residual}, yardstick=nominal, points=11)
    assert np.array_equal(curve.values, values) and curve.factors[np.argmin(np.abs(curve.factors - 1))] == 1.0
    # the design's own verification at the nominal is taken as it is; the other points are checked as before
    given = insensitivity_residual(scene, signal, T, theta_T, points=11, nominal_residual=nominal)
    assert given[values == EI][0] == nominal
    np.testing.assert_allclose(given[values != EI], residual[values != EI], rtol=1e-5, atol=0)
