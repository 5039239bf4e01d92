"""Rigid inverse dynamics (spec §9): the designed drive, its sampling, its peaks, and the slew-time limits."""

import math

import numpy as np
import pytest

from model.errors import InfeasibleSlew, InputError
from model.scene import load_scene
from model.simulate import simulate
from ocp.inverse import (check_limits, design_signal, enforce_limits, peak_values, rigid_design, rigid_signals,
                         shortest_feasible_time)
from ocp.profiles import make_profile
from ocp.shaping import shaped_profile, zv

EM = load_scene("em-Ke0.2")
THETA_T = math.pi / 4


def cycloidal(T, theta_T=THETA_T):
    return make_profile("cycloidal", theta_T, T)


@pytest.mark.parametrize("dt", [1e-3, 1e-4])
@pytest.mark.parametrize("preset, theta_T, T", [("em-Ke0.2", math.pi / 4, 4.0), ("jsv-1m", math.pi / 6, 2.0)])
def test_rigid_model_driven_by_the_design_ends_at_target_at_rest(preset, theta_T, T, dt):
    """Spec §9 property 1: the RIGID model under the designed voltage / torque follows theta_des and stops at
    theta_T. The signal is sampled every dt and held linearly; that hold errs by -dt^2/8 f'' inside each step,
    and over the slew the angle error is about (dt^2/12) T theta_dddot(0) (the torque's f' is equal at both ends,
    so the first-order term cancels): 1.6e-7 rad for pi/4 in 4 s and 4e-7 rad for pi/6 in 2 s at 1 ms, i.e.
    below the 1e-6 tolerance, and 100 times smaller at 0.1 ms."""
    scene = load_scene(preset).with_model(rigid=True)
    profile = make_profile("cycloidal", theta_T, T)
    signal = design_signal(scene, profile, dt=dt)
    traj = simulate(scene, signal, 2 * T, rtol=1e-10, atol=1e-12)
    assert traj.success
    assert abs(traj["theta"][-1] - theta_T) < 1e-6
    assert abs(traj["theta_dot"][-1]) < 1e-6
    slew = traj.t <= T
    tracking = np.max(np.abs(traj["theta"][slew] - profile.evaluate(traj.t[slew])[0]))
    assert tracking < 1e-6


def test_design_is_J_theta_ddot_plus_B_theta_dot_with_the_scene_constants():
    """T = J_tot theta_ddot + B theta_dot, i = T / k_t, V = R_a i + L_a di/dt + k_e theta_dot with the scene's
    inertia_total, torque_constant and emf_constant (geared lab-link: n = 70, efficiency 0.621)."""
    scene = load_scene("lab-link")
    profile = make_profile("poly4567", 1.0, 1.5)
    t = np.linspace(0, 1.5, 301)
    th, thd, thdd, thddd = profile.evaluate(t)
    J, m = scene.inertia_total, scene.motor
    s = rigid_signals(scene, profile, t)
    torque = J * thdd + m.B * thd
    np.testing.assert_allclose(s["torque"], torque, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(s["current"], torque / (70 * 0.621 * m.K_m), rtol=1e-13, atol=1e-15)
    volt = m.R_a * s["current"] + m.L_a * (J * thddd + m.B * thdd) / m.torque_constant + 70 * m.K_b * thd
    np.testing.assert_allclose(s["voltage"], volt, rtol=1e-13, atol=1e-14)


def test_voltage_jumps_by_L_a_J_jerk_over_k_t_at_start_and_end():
    """The cycloidal jerk jumps at 0 and T, so V(0+) = V(T-) = L_a J 4 pi^2 theta_T / (T^3 k_t) (i continuous).
    The signal starts at t = 0 with V(0+), has an exact sample at T (the left limit) followed by V = 0 at T."""
    T = 4.0
    sig = design_signal(EM, cycloidal(T))
    m = EM.motor
    jump = m.L_a * EM.inertia_total * 4 * math.pi**2 * THETA_T / T**3 / m.torque_constant
    assert sig.names == ("voltage",)
    assert sig.t[0] == 0.0 and sig.values[0, 0] == pytest.approx(jump, rel=1e-12)
    assert sig.t[-2] == sig.t[-1] == T
    assert sig.values[-2, 0] == pytest.approx(jump, rel=1e-9) and sig.values[-1, 0] == 0.0
    assert np.max(np.diff(sig.t)) <= 1e-3 * (1 + 1e-12)
    assert np.count_nonzero(np.diff(sig.t) == 0) == 1


def test_without_inductance_the_design_drops_L_a():
    """Designed for the model that is simulated: with model.inductance = false, V = R_a i + k_e theta_dot."""
    sig = design_signal(EM.with_model(inductance=False), cycloidal(4.0))
    assert sig.values[0, 0] == 0.0 and sig.values[-2, 0] == pytest.approx(0.0, abs=1e-12)


def test_torque_and_angle_drives_get_their_columns():
    profile = make_profile("cycloidal", math.pi / 6, 2.0)
    torque = design_signal(load_scene("jsv-1m"), profile)
    assert torque.names == ("torque",) and torque.values[-1, 0] == 0.0
    angle_scene = load_scene("jsv-1m").replace("drive.kind", "angle")
    angle = design_signal(angle_scene, profile)
    assert angle.names == ("theta", "theta_dot", "theta_ddot")
    np.testing.assert_allclose(angle.values[-1], [math.pi / 6, 0, 0], atol=0)
    design = rigid_design(angle_scene, profile)
    assert design.peak_current is None and design.peak_voltage is None


def test_cycloidal_peaks_match_closed_forms():
    """With a = 2 pi theta_T / T^2, v = theta_T / T, w = 2 pi t / T: i = (J a sin w + B v (1 - cos w)) / k_t and
    V = S sin w + C cos w + D (1 - cos w), so peak i = (B v + sqrt((J a)^2 + (B v)^2)) / k_t and
    peak V = D + sqrt(S^2 + (C - D)^2); B = 0 gives peak i = J a / k_t."""
    for scene in (EM, EM.replace("motor.B", 0.0), load_scene("lab-link")):
        T = 2.5
        J, m = scene.inertia_total, scene.motor
        k_t, k_e = m.torque_constant, m.emf_constant
        a, v = 2 * math.pi * THETA_T / T**2, THETA_T / T
        design = rigid_design(scene, cycloidal(T))
        i_peak = (m.B * v + math.hypot(J * a, m.B * v)) / k_t
        S = (m.R_a * J * a + m.L_a * m.B * a) / k_t
        C = m.L_a * J * a * 2 * math.pi / T / k_t
        D = m.R_a * m.B * v / k_t + k_e * v
        assert design.peak_current == pytest.approx(i_peak, rel=1e-11)
        assert design.peak_voltage == pytest.approx(D + math.hypot(S, C - D), rel=1e-11)
        assert design.peak_torque == pytest.approx(i_peak * k_t, rel=1e-11)
        if m.B == 0:
            assert design.peak_current == pytest.approx(J * a / k_t, rel=1e-11)


@pytest.mark.parametrize("vmax, imax", [(None, 10.0), (12.0, None), (12.0, 10.0), (4.0, 10.0)])
def test_shortest_feasible_time_makes_the_binding_limit_exactly_active(vmax, imax):
    T_min = shortest_feasible_time(EM, "cycloidal", THETA_T, vmax=vmax, imax=imax)
    peaks = peak_values(EM, cycloidal(T_min))
    ratios = [p / lim for p, lim in ((peaks["voltage"], vmax), (peaks["current"], imax)) if lim is not None]
    assert max(ratios) == pytest.approx(1.0, rel=1e-6)
    assert not check_limits(EM, rigid_design(EM, cycloidal(T_min * (1 - 1e-4))), vmax, imax).feasible
    assert check_limits(EM, rigid_design(EM, cycloidal(T_min * (1 + 1e-4))), vmax, imax).feasible


def test_shortest_time_for_current_limit_without_friction_is_closed_form():
    """B = 0: peak i = J 2 pi theta_T / (T^2 k_t), so T_min = sqrt(J 2 pi theta_T / (k_t imax))."""
    scene = EM.replace("motor.B", 0.0)
    T_min = shortest_feasible_time(scene, "cycloidal", THETA_T, imax=10.0)
    closed = math.sqrt(scene.inertia_total * 2 * math.pi * THETA_T / (scene.motor.torque_constant * 10.0))
    assert T_min == pytest.approx(closed, rel=1e-9)


def test_infeasible_limits_raise_naming_the_shortest_time():
    """The rigid cycloidal design of pi/4 in 2 s on em-Ke0.2 needs 11.6 A (9.6 A in 2.2 s)."""
    design = rigid_design(EM, cycloidal(2.0))
    assert design.peak_current == pytest.approx(11.6, abs=0.05)
    assert rigid_design(EM, cycloidal(2.2)).peak_current == pytest.approx(9.6, abs=0.05)
    with pytest.raises(InfeasibleSlew) as err:
        enforce_limits(EM, design, vmax=None, imax=10.0)
    T_min = err.value.shortest_time
    assert 2.0 < T_min < 2.2
    text = str(err.value)
    assert "needs 11.6 A > imax 10 A" in text
    assert f"shortest feasible time for this profile is {math.ceil(T_min * 1000) / 1000:g} s" in text
    assert enforce_limits(EM, rigid_design(EM, cycloidal(2.2)), imax=10.0).feasible


def test_limits_only_apply_to_a_voltage_drive():
    scene = load_scene("jsv-1m")
    with pytest.raises(InputError, match="voltage drive"):
        check_limits(scene, rigid_design(scene, cycloidal(2.0)), imax=1.0)


def test_acceleration_jumps_are_refused_with_inductance():
    """A trapezoidal velocity needs voltage impulses when L_a > 0 (spec §9); without inductance it is fine,
    and its jumps (at f_a T, (1 - f_a) T and T) are sample pairs."""
    trap = make_profile("trapezoidal", THETA_T, 4.0, accel_fraction=0.25)
    with pytest.raises(InputError, match="impulses"):
        rigid_design(EM, trap)
    sig = design_signal(EM.with_model(inductance=False), trap)
    assert sorted(sig.t[1:][np.diff(sig.t) == 0]) == [1.0, 3.0, 4.0]


def test_shaped_profile_design_keeps_interior_jumps_and_has_a_shortest_time():
    shaped = shaped_profile(cycloidal(4.0), zv(8.9))
    sig = design_signal(EM, shaped)
    jumps = sig.t[1:][np.diff(sig.t) == 0]
    np.testing.assert_allclose(jumps, np.unique(shaped.breakpoints)[1:])
    T_min = shortest_feasible_time(EM, shaped, vmax=24.0, imax=10.0)
    assert T_min > shaped.shaper.duration
    assert peak_values(EM, shaped.with_time(T_min))["current"] == pytest.approx(10.0, rel=1e-6)
