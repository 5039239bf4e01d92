"""Input shapers: impulse conventions, residual vibration vs closed form and literature, convolution."""

import math

import numpy as np
import pytest

from ocp.profiles import make_profile
from ocp.shaping import Shaper, ei, shape_signal, shaped_profile, zv, zvd

F = 1.7  # Hz, design frequency


def reference_residual(A, t, f_hz):
    """Classical undamped residual V(w) = |sum_k A_k exp(i w t_k)|, written independently of the module."""
    w = 2 * math.pi * f_hz
    return abs(sum(a * complex(math.cos(w * tk), math.sin(w * tk)) for a, tk in zip(A, t)))


def test_undamped_impulse_conventions():
    T = 1 / F
    for shaper, A, t in [
        (zv(F), [0.5, 0.5], [0, T / 2]),
        (zvd(F), [0.25, 0.5, 0.25], [0, T / 2, T]),
        (ei(F, V_tol=0.05), [1.05 / 4, 0.95 / 2, 1.05 / 4], [0, T / 2, T]),
    ]:
        np.testing.assert_allclose(shaper.amplitudes, A, rtol=1e-15)
        np.testing.assert_allclose(shaper.times, t, rtol=1e-15)
        assert shaper.duration == pytest.approx(t[-1], rel=1e-15)


@pytest.mark.parametrize("zeta", [0.0, 0.02, 0.1, 0.3])
def test_damped_zv_zvd_conventions(zeta):
    K = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    T_d = 1 / (F * math.sqrt(1 - zeta**2))
    np.testing.assert_allclose(zv(F, zeta).amplitudes, np.array([1, K]) / (1 + K), rtol=1e-14)
    np.testing.assert_allclose(zv(F, zeta).times, [0, T_d / 2], rtol=1e-14)
    np.testing.assert_allclose(zvd(F, zeta).amplitudes, np.array([1, 2 * K, K**2]) / (1 + K) ** 2, rtol=1e-14)
    np.testing.assert_allclose(zvd(F, zeta).times, [0, T_d / 2, T_d], rtol=1e-14)


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.2])
@pytest.mark.parametrize("make", [zv, zvd, ei])
def test_amplitudes_sum_to_one_and_times_start_at_zero(make, zeta):
    s = make(F, zeta)
    assert s.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
    assert s.times[0] == 0.0 and np.all(np.diff(s.times) > 0)


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.2, 0.5])
@pytest.mark.parametrize("make", [zv, zvd])
def test_zero_residual_at_the_design_frequency(make, zeta):
    assert make(F, zeta).residual(F, zeta) < 1e-12


@pytest.mark.parametrize(
    "make, literature",
    [(zv, 0.156), (zvd, 0.024), (lambda f: ei(f, V_tol=0.05), 0.024)],
    ids=["ZV", "ZVD", "EI5"],
)
@pytest.mark.parametrize("error", [-0.10, +0.10])
def test_residual_at_10_percent_frequency_error(make, literature, error):
    """Against the closed form (tight) and against the rounded literature values (+-0.002).

    Undamped closed forms: ZV |cos(pi r/2)|, ZVD cos^2(pi r/2), EI |(1+V)/2 cos(pi r) + (1-V)/2|, r = f/f_0.
    """
    s = make(F)
    f = (1 + error) * F
    value = s.residual(f)
    assert value == pytest.approx(reference_residual(s.amplitudes, s.times, f), abs=1e-14)
    assert value == pytest.approx(literature, abs=0.002)


def test_closed_form_residual_curves():
    r = np.linspace(0.5, 1.5, 41)
    V = 0.05
    for make, curve in [
        (zv, np.abs(np.cos(np.pi * r / 2))),
        (zvd, np.cos(np.pi * r / 2) ** 2),
        (lambda f: ei(f, V_tol=V), np.abs((1 + V) / 2 * np.cos(np.pi * r) + (1 - V) / 2)),
    ]:
        s = make(F)
        np.testing.assert_allclose([s.residual(x * F) for x in r], curve, atol=1e-14)


def test_undamped_ei_residual_at_design_frequency_is_V_tol():
    for V in (0.02, 0.05, 0.1):
        assert ei(F, V_tol=V).residual(F) == pytest.approx(V, abs=1e-14)


@pytest.mark.parametrize("zeta", [0.02, 0.1, 0.2])
def test_damped_ei_curve_fit(zeta):
    """Singhose's fits reproduce V_tol at the design frequency to about 0.003 and keep the residual
    below V_tol over a band of about +-10 % for V_tol = 0.05."""
    s = ei(F, zeta, V_tol=0.05)
    assert s.residual(F, zeta) == pytest.approx(0.05, abs=0.003)
    band = [s.residual(x * F, zeta) for x in np.linspace(0.9, 1.1, 81)]
    assert max(band) < 0.055


def test_shaped_step_is_a_staircase():
    t = np.linspace(0.0, 3.0, 301)
    s = zvd(F)
    ts, ys = shape_signal(t, np.ones_like(t), s)
    assert ts[-1] == pytest.approx(t[-1] + s.duration, rel=1e-14)
    cumulative = np.cumsum(s.amplitudes)
    expected = cumulative[np.searchsorted(s.times, ts, side="right") - 1]
    np.testing.assert_allclose(ys, expected, atol=1e-15)
    for tk in s.times:  # every original sample time, shifted by every impulse time, is on the grid
        assert np.all(np.min(np.abs(ts[None, :] - (t + tk)[:, None]), axis=1) < 1e-12)


def test_shape_signal_on_a_nonuniform_grid_is_the_sum_of_shifted_copies():
    rng = np.random.default_rng(0)
    t = np.sort(np.concatenate([[0.0, 2.0], rng.uniform(0, 2, 50)]))
    y = np.sin(3 * t) * t
    s = ei(F, 0.1)
    ts, ys = shape_signal(t, y, s)
    expected = sum(a * np.interp(ts - tk, t, y, left=0.0, right=y[-1]) for a, tk in zip(s.amplitudes, s.times))
    np.testing.assert_allclose(ys, expected, atol=1e-14)
    assert np.all(np.diff(ts) > 0)


def test_shaped_profile_keeps_total_time_and_ends_at_rest():
    p = make_profile("cycloidal", 0.8, 2.5)
    for shaper in (zv(F), zvd(F, 0.05), ei(F, 0.1)):
        sp = shaped_profile(p, shaper)
        assert sp.T == pytest.approx(p.T, rel=1e-14)
        end = sp.evaluate(np.array([sp.T, sp.T + 1.0]))
        np.testing.assert_allclose(end[0], p.theta_T, rtol=1e-14)
        np.testing.assert_allclose(end[1], 0.0, atol=1e-14)
        start = sp.evaluate(np.array([-1.0, 0.0]))
        np.testing.assert_allclose(start[:2], 0.0, atol=1e-15)
        # the shaped angle is the amplitude-weighted sum of the stretched base profile
        t = np.linspace(0, p.T, 7)
        base = p.with_time(p.T - shaper.duration)
        expected = sum(a * base.evaluate(t - tk) for a, tk in zip(shaper.amplitudes, shaper.times))
        np.testing.assert_allclose(sp.evaluate(t), expected, rtol=1e-14, atol=1e-14)
        assert sp.with_time(4.0).T == pytest.approx(4.0, rel=1e-14)


def test_shaped_profile_rejects_a_shaper_longer_than_the_slew():
    with pytest.raises(ValueError, match="^T ="):
        shaped_profile(make_profile("poly345", 1.0, 0.5), zvd(1.0))  # ZVD lasts 1 s


@pytest.mark.parametrize(
    "call, field",
    [
        (lambda: zv(0.0), "f_hz"),
        (lambda: zvd(math.nan), "f_hz"),
        (lambda: zv(1.0, 1.0), "zeta"),
        (lambda: ei(1.0, -0.1), "zeta"),
        (lambda: ei(1.0, 0.0, V_tol=0.0), "V_tol"),
        (lambda: ei(1.0, 0.4), "zeta"),
        (lambda: Shaper("x", np.array([0.5, 0.4]), np.array([0.0, 1.0])), "amplitudes"),
        (lambda: Shaper("x", np.array([0.5, 0.5]), np.array([0.1, 1.0])), "times"),
        (lambda: shape_signal(np.array([0.0, 0.0]), np.zeros(2), zv(1.0)), "t"),
        (lambda: shape_signal(np.array([0.0, 1.0]), np.zeros(3), zv(1.0)), "y"),
    ],
)
def test_bad_input_names_the_field(call, field):
    with pytest.raises(ValueError, match=f"^{field} ="):
        call()
