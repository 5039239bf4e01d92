"""Rest-to-rest profiles (spec §9): boundary values, exact derivatives, peaks, validation."""

import math

import numpy as np
import pytest

from ocp.profiles import PROFILE_KINDS, Profile, make_profile

THETA_T, T = 1.3, 2.0
# Jerk at t = 0 and t = T exactly (interior one-sided limits), in units of theta_T / T^3 (spec §9).
END_JERK = {"cycloidal": 4 * math.pi**2, "poly345": 60.0, "poly4567": 0.0, "trapezoidal": 0.0}


def profiles():
    """Every kind, plus trapezoidal variants including the triangular limit f_a = 1/2."""
    yield from (make_profile(k, THETA_T, T) for k in PROFILE_KINDS)
    yield make_profile("trapezoidal", -0.7, 3.0, accel_fraction=0.1)
    yield make_profile("trapezoidal", 0.7, 3.0, accel_fraction=0.5)


@pytest.mark.parametrize("p", list(profiles()), ids=lambda p: f"{p.kind}-{p.accel_fraction}")
def test_boundary_values_at_0_and_T_exactly(p):
    """Exact equalities: the shapes are evaluated mirrored about T/2, so the end values are exact."""
    (th0, w0, a0, j0), (th1, w1, a1, j1) = p.evaluate(np.array([0.0, p.T])).T
    assert (th0, w0, th1, w1) == (0.0, 0.0, p.theta_T, 0.0)
    if p.kind == "trapezoidal":  # acceleration jumps: +a_max just after 0, -a_max just before T
        a_max = p.theta_T / ((1 - p.accel_fraction) * p.accel_fraction * p.T**2)
        assert (a0, a1) == pytest.approx((a_max, -a_max), rel=1e-12)
    else:
        assert (a0, a1) == (0.0, 0.0)
    expected_jerk = END_JERK[p.kind] * p.theta_T / p.T**3
    assert (j0, j1) == pytest.approx((expected_jerk, expected_jerk), rel=1e-12)


@pytest.mark.parametrize("p", list(profiles()), ids=lambda p: f"{p.kind}-{p.accel_fraction}")
def test_at_rest_outside_the_slew(p):
    before, after = p.evaluate(np.array([-1.0, -1e-9])), p.evaluate(np.array([p.T + 1e-9, p.T + 5.0]))
    assert np.all(before == 0.0)
    assert np.all(after[0] == p.theta_T) and np.all(after[1:] == 0.0)


@pytest.mark.parametrize("p", list(profiles()), ids=lambda p: f"{p.kind}-{p.accel_fraction}")
def test_analytic_derivatives_match_central_differences(p):
    """Central difference with h = 1e-6 T: truncation O(h^2 f''') ~ 1e-12 relative, round-off
    ~ eps |f| / h ~ 1e-10 relative, so 1e-6 of the derivative's scale is a safe, still sharp bound
    (a wrong coefficient or a missing factor 2 pi fails it by orders of magnitude)."""
    h = 1e-6 * p.T
    # interior points away from the trapezoidal switches (where the acceleration jumps)
    t = np.linspace(0.0, p.T, 997)[1:-1]
    switches = np.append(p.breakpoints, np.inf)
    t = t[np.min(np.abs(t[:, None] - switches[None, :]), axis=1) > 10 * h]
    numeric = (p.evaluate(t + h)[:3] - p.evaluate(t - h)[:3]) / (2 * h)
    analytic = p.evaluate(t)[1:]
    for k in range(3):  # atol on the derivative's own scale, for points where it crosses zero
        np.testing.assert_allclose(numeric[k], analytic[k], rtol=1e-6, atol=1e-6 * np.abs(analytic[k]).max())


@pytest.mark.parametrize("kind", PROFILE_KINDS)
def test_theta_is_monotonic_for_positive_theta_T(kind):
    theta = make_profile(kind, THETA_T, T).evaluate(np.linspace(-0.1, T + 0.1, 20001))[0]
    assert np.all(np.diff(theta) >= 0.0)


@pytest.mark.parametrize("p", list(profiles()), ids=lambda p: f"{p.kind}-{p.accel_fraction}")
def test_peaks_closed_form_match_dense_numerical_max(p):
    """A grid of 200 001 points resolves a smooth maximum to O((dt/T)^2) ~ 1e-10 relative."""
    _, w, a, _ = p.evaluate(np.linspace(0.0, p.T, 200_001))
    assert p.peak_velocity == pytest.approx(np.abs(w).max(), rel=1e-8)
    assert p.peak_acceleration == pytest.approx(np.abs(a).max(), rel=1e-8)


def test_peak_values_of_the_literature():
    """Classical values: peak velocity 2, 15/8, 35/16 and 1/(1-f_a) times theta_T/T."""
    expected = {"cycloidal": 2.0, "poly345": 1.875, "poly4567": 2.1875, "trapezoidal": 1 / 0.75}
    for kind, ratio in expected.items():
        assert make_profile(kind, THETA_T, T).peak_velocity == pytest.approx(ratio * THETA_T / T, rel=1e-14)


@pytest.mark.parametrize("kind", PROFILE_KINDS)
def test_with_time_round_trip_and_time_scaling(kind):
    p = make_profile(kind, THETA_T, T, accel_fraction=0.3)
    q = p.with_time(3.0)
    assert q.T == 3.0 and (q.kind, q.theta_T, q.accel_fraction) == (kind, THETA_T, 0.3)
    assert q.with_time(T) == p
    # theta_q(c t) = theta_p(t) with c = 3/T, and the k-th derivative scales by c^-k
    t = np.linspace(0.0, T, 11)
    c = 3.0 / T
    np.testing.assert_allclose(q.evaluate(c * t) * c ** np.arange(4.0)[:, None], p.evaluate(t),
                               rtol=1e-12, atol=1e-12)


def test_jerk_jumps_flags_and_breakpoints():
    assert [make_profile(k, 1.0, T).jerk_jumps for k in PROFILE_KINDS] == [True, True, False, True]
    np.testing.assert_allclose(make_profile("trapezoidal", 1.0, 4.0).breakpoints, [0.0, 1.0, 3.0, 4.0])
    assert make_profile("poly4567", 1.0, T).breakpoints.size == 0


def test_evaluate_shapes():
    p = make_profile("cycloidal", THETA_T, T)
    assert p.evaluate(np.zeros(5)).shape == (4, 5)
    assert p.evaluate(0.5).shape == (4,)


@pytest.mark.parametrize(
    "args, kw, field",
    [
        (("sinusoid", 1.0, 1.0), {}, "kind"),
        (("cycloidal", 1.0, 0.0), {}, "T"),
        (("cycloidal", 1.0, -2.0), {}, "T"),
        (("cycloidal", 1.0, math.inf), {}, "T"),
        (("cycloidal", math.nan, 1.0), {}, "theta_T"),
        (("cycloidal", 0.0, 1.0), {}, "theta_T"),
        (("trapezoidal", 1.0, 1.0), {"accel_fraction": 0.0}, "accel_fraction"),
        (("trapezoidal", 1.0, 1.0), {"accel_fraction": 0.6}, "accel_fraction"),
        (("trapezoidal", 1.0, 1.0), {"accel_fraction": math.nan}, "accel_fraction"),
        (("cycloidal", 1.0, 1.0), {"accel_fractoin": 0.2}, "accel_fractoin"),
    ],
)
def test_bad_input_names_the_field(args, kw, field):
    with pytest.raises(ValueError, match=f"^{field} ="):
        make_profile(*args, **kw)


def test_direct_construction_is_validated_too():
    with pytest.raises(ValueError, match="^T ="):
        Profile("cycloidal", 1.0, 1.0).with_time(-1.0)


def test_values_match_the_spec_formulas():
    """Spec §9 written out independently, at interior times, for theta and all three derivatives."""
    tau = np.linspace(0.03, 0.97, 17)
    c, tpi = THETA_T, 2 * math.pi * tau
    spec = {
        "cycloidal": [tau - np.sin(tpi) / (2 * math.pi), 1 - np.cos(tpi),
                      2 * math.pi * np.sin(tpi), 4 * math.pi**2 * np.cos(tpi)],
        "poly345": [10 * tau**3 - 15 * tau**4 + 6 * tau**5, 30 * tau**2 - 60 * tau**3 + 30 * tau**4,
                    60 * tau - 180 * tau**2 + 120 * tau**3, 60 - 360 * tau + 360 * tau**2],
        "poly4567": [35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7,
                     140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6,
                     420 * tau**2 - 1680 * tau**3 + 2100 * tau**4 - 840 * tau**5,
                     840 * tau - 5040 * tau**2 + 8400 * tau**3 - 4200 * tau**4],
    }
    for kind, s in spec.items():
        expected = np.array(s) * c / T ** np.arange(4.0)[:, None]
        np.testing.assert_allclose(make_profile(kind, c, T).evaluate(tau * T), expected, rtol=1e-12, atol=1e-12)


def test_trapezoidal_phases():
    """Cruise at theta_dot_max = theta_T / ((1 - f_a) T); theta(f_a T) = theta_dot_max f_a T / 2."""
    p = make_profile("trapezoidal", THETA_T, 4.0, accel_fraction=0.25)
    w_max = THETA_T / (0.75 * 4.0)
    theta, w, a, j = p.evaluate(np.array([0.5, 1.0, 2.0, 2.9, 3.5]))
    np.testing.assert_allclose(w[1:4], w_max, rtol=1e-14)
    np.testing.assert_allclose(a, [w_max / 1.0, 0, 0, 0, -w_max / 1.0], rtol=1e-14)
    assert theta[1] == pytest.approx(w_max * 1.0 / 2, rel=1e-14)
    assert theta[2] == pytest.approx(THETA_T / 2, rel=1e-14)
    assert np.all(j == 0.0)
