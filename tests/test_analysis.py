"""Drive-connected modes against the free-hub and hub-locked problems, a hand-built model and issue 11's figures."""

import math

import numpy as np
import pytest

from model.analysis import coupled_frequencies, drive_modes, hub_locked_frequencies, residual_gramian
from model.dynamics import build_model
from model.scene import load_scene


def hand_built_modes(scene):
    """Complex poles (Im > 0) of the linear model written out from spec §8 with ``linearization``'s M0, K0.

    State [theta, q, theta_dot, q_dot(, i)]: M0 xdd = -K0 x + [T_m - B theta_dot; -C q_dot], modal damping
    C = diag(2 zeta omega_i m l^2), omega_i = P_i^2 sqrt(EI / (rho l^4)); the short-circuited motor (V = 0) gives
    T_m = n eta K_m i with L_a di/dt = -R_a i - n K_b theta_dot, or T_m = -n eta K_m n K_b theta_dot / R_a without
    inductance.
    """
    model = build_model(scene)
    M0, K0 = (np.array(a) for a in model.linearization(model.p))
    n = M0.shape[0]
    arm, mo = scene.arm, scene.motor
    omega = model.modes.P**2 * math.sqrt(arm.EI / (arm.rho * arm.length**4))
    D = np.zeros((n, n))
    D[0, 0] = mo.B
    D[1:, 1:] = np.diag(2 * scene.model.damping * omega * arm.rho * arm.length**3)
    kt, ke = mo.gear_ratio * mo.efficiency * mo.K_m, mo.gear_ratio * mo.K_b
    Minv = np.linalg.inv(M0)
    if scene.model.inductance:
        A = np.zeros((2 * n + 1, 2 * n + 1))
        A[2 * n, n] = -ke / mo.L_a
        A[2 * n, 2 * n] = -mo.R_a / mo.L_a
        A[n:2 * n, 2 * n] = Minv[:, 0] * kt
    else:
        A = np.zeros((2 * n, 2 * n))
        D[0, 0] += kt * ke / mo.R_a
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n, :n] = -Minv @ K0
    A[n:2 * n, n:2 * n] = -Minv @ D
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    return lam[np.argsort(np.abs(lam))]


def test_torque_drive_without_friction_is_the_free_hub_problem():
    """Torque 0 and B = 0 leave the hub free: the first-order eigenvalues are +-i omega of K0 z = omega^2 M0 z.

    Both are backward-stable eigensolvers on the same M0, K0 (ill-conditioning only through
    omega_max/omega_min ~ 6 here), so they agree to a few eps (seen: 8e-15); 1e-11 leaves a margin of 1000x.
    """
    scene = load_scene("jsv-3m").replace("motor.B", 0.0).with_model(damping=0.0)
    model = build_model(scene)
    modes = drive_modes(model)
    free = coupled_frequencies(model) / (2 * math.pi)
    assert modes.drive == "torque" and modes.frequency_hz.shape == free.shape == (3,)
    np.testing.assert_allclose(modes.natural_frequency_hz, free, rtol=1e-11)
    np.testing.assert_allclose(modes.frequency_hz, free, rtol=1e-11)
    np.testing.assert_allclose(modes.damping_ratio, 0.0, atol=1e-12)


@pytest.mark.parametrize("inductance", [True, False])
def test_voltage_drive_matches_a_hand_built_linear_model(inductance):
    """1-mode em-Ke0.2 with modal damping, current state or not: same poles as the model written out by hand.

    The matrices agree to round-off (CasADi's solve vs numpy's inverse; seen 8e-15); the poles are well separated, so
    rtol 1e-10 is ~1e3 eps times their condition number and far below any physical effect (1e-4 Hz).
    """
    scene = load_scene("em-Ke0.2").with_model(modes=1, damping=0.01, inductance=inductance)
    modes = drive_modes(build_model(scene))
    lam = hand_built_modes(scene)
    assert lam.shape == (1,)
    np.testing.assert_allclose(modes.frequency_hz, lam.imag / (2 * math.pi), rtol=1e-10)
    np.testing.assert_allclose(modes.natural_frequency_hz, np.abs(lam) / (2 * math.pi), rtol=1e-10)
    np.testing.assert_allclose(modes.damping_ratio, -lam.real / np.abs(lam), rtol=1e-10)


def test_angle_drive_rings_at_the_hub_locked_frequencies():
    """A held hub leaves the clamped arm, whose assumed modes are its exact eigenfunctions: P_i^2 sqrt(EI / rho l^4).

    The mass and stiffness come from quadrature of those mode shapes, P_i from the characteristic equation; they
    agree to round-off (seen: 6e-16 relative); 1e-9 leaves room for the quadrature of other mode sets.
    """
    for name in ("jsv-3m", "em-Ke0.2"):
        model = build_model(load_scene(name).replace("drive.kind", "angle").with_model(damping=0.0))
        modes = drive_modes(model)
        np.testing.assert_allclose(modes.natural_frequency_hz, hub_locked_frequencies(model) / (2 * math.pi),
                                   rtol=1e-9)
        np.testing.assert_allclose(modes.damping_ratio, 0.0, atol=1e-12)


def test_rigid_model_has_no_oscillatory_mode():
    modes = drive_modes(build_model(load_scene("em-Ke0.2").with_model(rigid=True)))
    assert modes.frequency_hz.shape == modes.natural_frequency_hz.shape == modes.damping_ratio.shape == (0,)


def test_lab_link_rings_near_3_5_hz_heavily_damped():
    """Issue 11: free-hub f1 = 4.645 Hz, but with the motor short-circuited through R_a it rings at ~3.5 Hz, heavily
    damped. The measured poles are pinned by the hand-built model (rtol 1e-10, as above) and compared with the
    issue's rounded figures to their last digit: 4.645 +- 0.0005 Hz, 3.5 +- 0.05 Hz.
    """
    scene = load_scene("lab-link")
    model = build_model(scene)
    modes = drive_modes(model)
    lam = hand_built_modes(scene)
    np.testing.assert_allclose(modes.frequency_hz, lam.imag / (2 * math.pi), rtol=1e-10)
    np.testing.assert_allclose(modes.damping_ratio, -lam.real / np.abs(lam), rtol=1e-10)
    f_free = coupled_frequencies(model)[0] / (2 * math.pi)
    assert f_free == pytest.approx(4.645, abs=5e-4)
    assert modes.frequency_hz[0] == pytest.approx(3.5, abs=0.05)
    assert modes.frequency_hz[0] == pytest.approx(3.5134, abs=1e-4)          # measured
    assert modes.natural_frequency_hz[0] == pytest.approx(3.6528, abs=1e-4)  # measured
    assert 0.25 < modes.damping_ratio[0] < 0.3                               # measured 0.2736: "heavily damped"
    # the higher modes barely feel the motor: within 0.2 % of the free-hub ones
    np.testing.assert_allclose(modes.frequency_hz[1:], coupled_frequencies(model)[1:] / (2 * math.pi), rtol=2e-3)


@pytest.mark.parametrize("name", ["em-Ke0.2", "jsv-3m"])
def test_residual_gramian_is_the_squared_residual_of_the_free_arm(name):
    """x' Q x against the simulated free response of the nonlinear model (u = 0) from a small state x: the
    integral of the tip deflection squared over the horizon by Simpson's rule on a 0.1 ms grid. em-Ke0.2 holds a
    stiff electrical pole (|A| ~ 1e6 /s), jsv-3m a free hub (a double integrator). The state is ~1e-6 of the arm,
    so the nonlinear terms are ~1e-6 relative and the integrator (rtol 1e-10) and Simpson (~1e-9 for the
    ~50 Hz third mode on 0.1 ms steps) stay below 1e-6: rtol 1e-5."""
    import scipy.integrate

    from model.simulate import DriveSignal, simulate

    model = build_model(load_scene(name))
    horizon = 2.0
    Q = residual_gramian(model, horizon)
    np.testing.assert_allclose(Q, Q.T, rtol=0, atol=1e-14 * np.abs(Q).max())
    x0 = np.random.default_rng(1).normal(size=model.nx) * 1e-6
    x0[model.index("theta")] = 0.3                          # the hub angle is cyclic: it must not count
    t = np.linspace(0.0, horizon, 20001)
    zero = DriveSignal(np.array([0.0, horizon]), np.zeros((2, model.nu)), names=model.input_names)
    traj = simulate(model, zero, horizon, t_out=t, x0=x0, rtol=1e-10, atol=1e-16)
    assert traj.success
    expected = scipy.integrate.simpson(traj["tip_deflection"] ** 2, x=t)
    assert float(x0 @ Q @ x0) == pytest.approx(expected, rel=1e-5)


def test_residual_gramian_of_a_zero_horizon_or_a_bad_one():
    model = build_model(load_scene("em-Ke0.2"))
    np.testing.assert_array_equal(residual_gramian(model, 0.0), 0.0)
    with pytest.raises(ValueError, match="horizon"):
        residual_gramian(model, float("nan"))
