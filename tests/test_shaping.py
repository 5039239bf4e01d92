"""Input shapers: impulse conventions, residual vibration vs closed form and literature, bands, convolution."""

import math

import numpy as np
import pytest

from ocp.profiles import make_profile
from ocp.shaping import (SHAPERS, Shaper, ei, ei2, ei3, insensitivity, make_shaper, mzv, shape_signal,
                         shaped_profile, zv, zvd)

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
    """The damped EI reproduces V_tol at the design frequency to about 0.003 (the accuracy of Singhose's fits,
    which it replaced) and keeps the residual below V_tol over a band of about +-10 % for V_tol = 0.05."""
    s = ei(F, zeta, V_tol=0.05)
    assert s.residual(F, zeta) == pytest.approx(0.05, abs=0.003)
    band = [s.residual(x * F, zeta) for x in np.linspace(0.9, 1.1, 81)]
    assert max(band) < 0.055


def damped_residual(A, t, f_hz, zeta):
    """V = exp(-zeta w t_N) |sum A_k exp(zeta w t_k) exp(i w_d t_k)| (Singer & Seering), written out again;
    ``f_hz`` scalar or array."""
    w = 2 * np.pi * np.asarray(f_hz, dtype=float)
    wd = w * math.sqrt(1 - zeta**2)
    re = sum(a * np.exp(zeta * w * (tk - t[-1])) * np.cos(wd * tk) for a, tk in zip(A, t))
    im = sum(a * np.exp(zeta * w * (tk - t[-1])) * np.sin(wd * tk) for a, tk in zip(A, t))
    return np.hypot(re, im)


def test_undamped_closed_forms_and_durations():
    """The literature's undamped impulse trains (Singhose & Seering; the ones Klipper ships) and durations in
    periods T: ZV 1/2, MZV 3/4, ZVD 1, EI 1, two-hump EI 3/2, three-hump EI 2."""
    T, V = 1 / F, 0.05
    r2 = math.sqrt(2)
    X = (V**2 * (math.sqrt(1 - V**2) + 1)) ** (1 / 3)
    a2 = (3 * X**2 + 2 * X + 3 * V**2) / (16 * X)
    a3 = (1 + 3 * V + 2 * math.sqrt(2 * V * (V + 1))) / 16
    expected = {
        "mzv": ([1 - 1 / r2, r2 - 1, 1 - 1 / r2], [0, 3 * T / 8, 3 * T / 4]),
        "ei2": ([a2, 0.5 - a2, 0.5 - a2, a2], [0, T / 2, T, 3 * T / 2]),
        "ei3": ([a3, (1 - V) / 4, (1 + V) / 2 - 2 * a3, (1 - V) / 4, a3], [0, T / 2, T, 3 * T / 2, 2 * T]),
    }
    for name, (A, t) in expected.items():
        s = make_shaper(name, F)
        np.testing.assert_allclose(s.amplitudes, A, rtol=1e-14)
        np.testing.assert_allclose(s.times, t, rtol=1e-14)
    periods = {"zv": 0.5, "mzv": 0.75, "zvd": 1.0, "ei": 1.0, "ei2": 1.5, "ei3": 2.0}
    for name, n in periods.items():
        s = make_shaper(name, F)
        assert s.duration == pytest.approx(n * T, rel=1e-14)
        assert (s.frequency_hz, s.zeta) == (F, 0.0)


def test_the_solved_family_tends_to_the_undamped_closed_forms():
    """At zeta = 1e-9 the defining equations are solved numerically from a guess on a 1e-4 grid; their solution
    is the literature's closed form, to O(zeta) = 1e-9 (asserted to 1e-8)."""
    for make in (ei, ei2, ei3):
        solved, closed = make(F, 1e-9), make(F)
        np.testing.assert_allclose(solved.amplitudes, closed.amplitudes, atol=1e-8)
        np.testing.assert_allclose(solved.times * F, closed.times * F, atol=1e-8)


LITERATURE_5PCT_WIDTHS = {"zv": 0.064, "mzv": 0.103, "zvd": 0.287, "ei": 0.399, "ei2": 0.725, "ei3": 0.964}


@pytest.mark.parametrize("name", list(LITERATURE_5PCT_WIDTHS))
def test_five_percent_band_widths_of_the_literature(name):
    """Undamped 5 % bands (normalised by the design frequency) against the literature's 3-decimal figures.

    The measured width is within half a unit of the last printed digit (0.0005: the figures are rounded, ZV's
    exact 0.06369 is printed 0.064), so the residual is <= 5 % over the stated width less that rounding and the
    band is not wider than stated by more than it. The residual is then checked independently on 4001 points of
    the band (<= 5 % to round-off) and just outside its edges (> 5 %).
    """
    s = make_shaper(name, F)
    band = insensitivity(s)
    assert abs(band.width - LITERATURE_5PCT_WIDTHS[name]) <= 5e-4
    inside = damped_residual(s.amplitudes, s.times, np.linspace(band.low, band.high, 4001) * F, 0.0)
    assert inside.max() <= 0.05 + 1e-12
    for r in (band.low - 1e-6, band.high + 1e-6):
        assert damped_residual(s.amplitudes, s.times, r * F, 0.0) > 0.05


def test_band_edges_against_closed_forms():
    """Edges where the undamped closed-form residuals reach the tolerance V: ZV |cos(pi r/2)|, ZVD cos^2(pi r/2),
    EI (V_tol = V) |(1+V)/2 cos(pi r) + (1-V)/2|, MZV |2a cos(3 pi r/4) + b|. Edges are bracketed to 1e-13: 1e-10."""
    a, b = 1 - math.sqrt(0.5), math.sqrt(2) - 1
    for V in (0.02, 0.05, 0.1):
        zv_low = 2 * math.acos(V) / math.pi
        zvd_low = 2 * math.acos(math.sqrt(V)) / math.pi
        ei_low = math.acos((3 * V - 1) / (1 + V)) / math.pi
        cases = [(zv(F), zv_low, 2 - zv_low), (zvd(F), zvd_low, 2 - zvd_low), (ei(F, V_tol=V), ei_low, 2 - ei_low),
                 (mzv(F), 4 * math.acos((V - b) / (2 * a)) / (3 * math.pi),
                  4 * math.acos((-V - b) / (2 * a)) / (3 * math.pi))]
        for s, low, high in cases:
            band = insensitivity(s, V)
            assert (band.low, band.high) == (pytest.approx(low, abs=1e-10), pytest.approx(high, abs=1e-10)), s.name


def test_empty_and_unbounded_bands():
    # an EI whose hump (0.1) is above the 5 % line has no 5 % band
    band = insensitivity(ei(F, V_tol=0.1))
    assert (band.low, band.high, band.width) == (1.0, 1.0, 0.0)
    # heavily damped EI3: above the design only its last impulse (0.034 < 5 %) still rings
    s = ei3(F, 0.25)
    assert s.amplitudes[-1] < 0.05 and insensitivity(s).high == math.inf
    assert damped_residual(s.amplitudes, s.times, np.linspace(1, 50, 20001) * F, 0.25).max() <= 0.05


DAMPED = [("zv", 0.3), ("mzv", 0.3), ("zvd", 0.3), ("ei", 0.3), ("ei2", 0.3), ("ei3", 0.25)]


@pytest.mark.parametrize("name, zeta_max", DAMPED)
def test_damped_shapers_meet_their_design_conditions(name, zeta_max):
    """At the design frequency and damping: zero residual (ZV, MZV, ZVD, EI2) or the hump V_tol (EI, EI3), from
    the residual written out independently; exact shapers give round-off, 1e-12. Amplitudes positive, sum 1."""
    for zeta in (0.02, 0.1, 0.2, zeta_max):
        s = make_shaper(name, F, zeta)
        assert np.all(s.amplitudes > 0) and s.amplitudes.sum() == pytest.approx(1.0, abs=1e-14)
        assert (s.frequency_hz, s.zeta) == (F, zeta)
        design = damped_residual(s.amplitudes, s.times, F, zeta)
        assert design == pytest.approx(0.05 if name in ("ei", "ei3") else 0.0, abs=1e-12)


@pytest.mark.parametrize("make, humps, zeros", [(ei, 1, 2), (ei2, 2, 3), (ei3, 3, 4)], ids=["EI", "EI2", "EI3"])
@pytest.mark.parametrize("zeta", [0.05, 0.2])
def test_damped_ei_family_has_its_humps_at_v_tol_and_zeros_between(make, humps, zeros, zeta):
    """On a 2e-5 grid of the independent residual over the 5 % band: exactly ``humps`` local maxima, each V_tol
    (grid error ~ V'' h^2 < 1e-7, asserted 1e-6), and ``zeros`` local minima that vanish (grid error
    ~ |V'| h < 1e-4, asserted 1e-3)."""
    s = make(F, zeta)
    band = insensitivity(s)
    r = np.arange(band.low, band.high, 2e-5)
    V = damped_residual(s.amplitudes, s.times, r * F, zeta)
    i = np.arange(1, r.size - 1)
    maxima = V[i[(V[i] > V[i - 1]) & (V[i] >= V[i + 1])]]
    minima = V[i[(V[i] < V[i - 1]) & (V[i] <= V[i + 1])]]
    assert maxima.size == humps and minima.size == zeros
    np.testing.assert_allclose(maxima, 0.05, atol=1e-6)
    assert maxima.max() <= 0.05 + 1e-12 and minima.max() < 1e-3


def test_damped_ei_amplitudes_match_singhose_curve_fits():
    """Singhose et al.'s fits (0 <= zeta <= 0.3, V_tol = 0.05; Klipper's EI) give the amplitudes to ~2e-3.

    Their t_2 differs by up to 0.012 T_d: the fits pin t_3 = T_d and drop the hump's zero slope, this module
    keeps the hump at the design frequency; only the amplitudes are compared, to 2e-3 (seen: 1.8e-3).
    """
    V = 0.05
    for z in np.linspace(0.0, 0.3, 7):
        a1 = 0.24968 + 0.24961 * V + (0.80008 + 1.23328 * V) * z + (0.49599 + 3.17316 * V) * z**2
        a3 = 0.25149 + 0.21474 * V + (-0.83249 + 1.41498 * V) * z + (0.85181 - 4.90094 * V) * z**2
        np.testing.assert_allclose(ei(F, z).amplitudes, [a1, 1 - a1 - a3, a3], atol=2e-3)


def test_damped_durations():
    """ZV, MZV, ZVD keep their fractions of the damped period exactly; the EI family's solved durations lie
    within 3 % of theirs in undamped periods (EI: 1 T, a little below T_d; EI2: 1.5 T; EI3: 2 T)."""
    for zeta in (0.1, 0.3):
        T_d = 1 / (F * math.sqrt(1 - zeta**2))
        for make, n in ((zv, 0.5), (mzv, 0.75), (zvd, 1.0)):
            assert make(F, zeta).duration == pytest.approx(n * T_d, rel=1e-14)
        assert ei(F, zeta).duration < T_d
        for make, n, z in ((ei, 1.0, zeta), (ei2, 1.5, zeta), (ei3, 2.0, min(zeta, 0.25))):
            assert make(F, z).duration == pytest.approx(n / F, rel=0.03)


def test_make_shaper_builds_every_name():
    assert set(SHAPERS) == {"zv", "mzv", "zvd", "ei", "ei2", "ei3"}
    for name in SHAPERS:
        s = make_shaper(name, F, 0.05)
        assert s.name == name.upper() and s.frequency_hz == F and s.zeta == 0.05
    assert make_shaper("ei2", F, 0.0, V_tol=0.1).residual(1.1 * F) < 0.1 + 1e-12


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
        (lambda: make_shaper("foo", 1.0), "name"),
        (lambda: make_shaper(None, 1.0), "name"),
        (lambda: make_shaper("ZV", 1.0), "name"),
        (lambda: make_shaper("mzv", -1.0), "f_hz"),
        (lambda: make_shaper("ei2", math.inf), "f_hz"),
        (lambda: make_shaper("zvd", "1"), "f_hz"),
        (lambda: make_shaper("ei3", 1.0, math.nan), "zeta"),
        (lambda: make_shaper("mzv", 1.0, True), "zeta"),
        (lambda: make_shaper("ei2", 1.0, 0.31), "zeta"),
        (lambda: make_shaper("ei3", 1.0, 0.26), "zeta"),
        (lambda: make_shaper("ei2", 1.0, 0.3, V_tol=0.1), "zeta"),   # the positive solution ends at 0.29
        (lambda: make_shaper("zv", 1.0, V_tol=0.05), "V_tol"),
        (lambda: make_shaper("ei", 1.0, vtol=0.05), "vtol"),
        (lambda: make_shaper("ei3", 1.0, V_tol=1.0), "V_tol"),
        (lambda: insensitivity(zv(1.0), 0.0), "tolerance"),
        (lambda: insensitivity(zv(1.0), 1.0), "tolerance"),
        (lambda: insensitivity(Shaper("x", np.array([0.5, 0.5]), np.array([0.0, 1.0]))), "frequency_hz"),
    ],
)
def test_bad_input_names_the_field(call, field):
    with pytest.raises(ValueError, match=f"^{field} ="):
        call()
