"""NLX on its composite (panel) rule (model.lagrangian.nlx_tables) against the single-rule NLX it replaces.

From 6 modes on (n_g >= 40) NLX integrates on round(n_g / 8) Gauss panels of 10 nodes, its cumulative shortening
matrix block lower-triangular, instead of one n_g-point rule with a dense one. Both are discretisations of the same
integrals, so they agree to their discretisation errors, which we hold against a converged 80-point single rule:
at the slopes a verification meets (max v_s^2 ~ 0.003) both are exact to ~1e-12, and at large slopes the panel
rule must be at least as close to the converged rule as the single rule was. A short simulation checks that the
tip deflection (what a verification measures) is the same to 1e-10 m.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import model.dynamics as dynamics
from model.lagrangian import NLX_PANELS_FROM, nlx_tables, quadrature_mechanics
from model.modes import mode_set, quadrature_tables
from model.scene import load_scene
from model.simulate import simulate
from ocp.inverse import rigid_design
from ocp.profiles import make_profile
from ocp.verify import high_fidelity, residual_metrics, verify

CASES = {"em-Ke0.2": (math.pi / 4, 2.2), "lab-link": (math.pi / 2, 0.6), "em-payload": (math.pi / 4, 4.0)}


def modes_of(scene, n):
    arm = scene.arm
    return mode_set(n, scene.root.K_e, scene.payload.mass / arm.mass,
                    scene.payload.inertia / (arm.mass * arm.length**2))


def mechanics_function(scene, tab, panels: bool) -> ca.Function:
    """(q, qd, thd) -> [vec(M); h; grad_U; T; U; tip deflection; tip shortening] of NLX."""
    N = tab.phi.shape[1]
    q, qd, thd = ca.SX.sym("q", N), ca.SX.sym("qd", N), ca.SX.sym("thd")
    m = quadrature_mechanics(scene, tab, "NLX", q, qd, thd, scene.arm.EI, scene.hub.inertia, panels=panels)
    return ca.Function("mech", [q, qd, thd], [ca.vertcat(ca.vec(m.M), m.h, m.grad_U, m.T, m.U, m.tip_deflection,
                                                         m.tip_shortening)])


def states(tab, rng, slope_sq: float, count: int = 4):
    """Random (q, qd, thd): q with max over the nodes of v_s^2 = slope_sq (higher modes 1/i^2 smaller), q_dot
    with max |v_s_dot| = 10 sqrt(slope_sq) [1/s], |theta_dot| <= 3 rad/s."""
    N = tab.phi.shape[1]
    out = []
    for _ in range(count):
        q, qd = rng.normal(size=N) / np.arange(1, N + 1) ** 2, rng.normal(size=N)
        q *= math.sqrt(slope_sq) / np.abs(tab.dphi @ q).max()
        qd *= 10 * math.sqrt(slope_sq) / np.abs(tab.dphi @ qd).max()
        out.append((q, qd, rng.uniform(-3, 3)))
    return out


def relative_error(f, ref, xs) -> float:
    a = np.hstack([np.array(f(*x)) for x in xs])
    b = np.hstack([np.array(ref(*x)) for x in xs])
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_panels_only_where_the_dense_rule_is_costly():
    scene = load_scene("em-Ke0.2")
    for n in (1, 3, 5):   # n_g 16, 23, 35: the single rule, unchanged
        tab = quadrature_tables(modes_of(scene, n))
        assert tab.zeta.size < NLX_PANELS_FROM and nlx_tables(tab) is tab
    rule = nlx_tables(quadrature_tables(modes_of(scene, 6)))
    assert rule.zeta.size == 50 and np.isclose(rule.w.sum(), 1.0, rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("n", [6, 8])
def test_resampled_mode_shapes_are_the_mode_shapes(name, n):
    """The panel rule's φ, φ', φ'' (interpolated from the Gauss tables) are the mode shapes at its nodes: 1e-11
    of each table's largest entry (the degree n_g - 1 interpolant of these entire functions is exact to ~1e-13;
    φ'' ~ P_N^2 ~ 500 loses a few digits more)."""
    modes = modes_of(load_scene(name), n)
    rule = nlx_tables(quadrature_tables(modes))
    for k, table in enumerate((rule.phi, rule.dphi, rule.ddphi)):
        exact = modes.shape(rule.zeta, k)
        assert np.abs(table - exact).max() <= 1e-11 * np.abs(exact).max()


@pytest.mark.parametrize("name", sorted(CASES))
def test_panel_nlx_is_the_single_rule_nlx_where_verifications_run(name):
    """At max v_s^2 = 0.003 (the high-fidelity verifications: peak slopes ~0.05) both rules are converged: M, h,
    grad U, T, U and the tip agree with the converged 80-point rule to 1e-11 relative (measured <= 3e-12; the
    modal form's own agreement with quadrature is 1e-12), and so with each other."""
    scene = high_fidelity(load_scene(name))
    tab = quadrature_tables(modes_of(scene, 6))
    new, old = mechanics_function(scene, tab, True), mechanics_function(scene, tab, False)
    ref = mechanics_function(scene, quadrature_tables(modes_of(scene, 6), 80), False)
    xs = states(tab, np.random.default_rng(1), 0.003)
    assert relative_error(new, ref, xs) <= 1e-11
    assert relative_error(new, old, xs) <= 1e-11


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("slope_sq", [0.1, 0.8])
def test_panel_nlx_at_large_slopes_is_at_least_as_exact(name, slope_sq):
    """Where the curvature's 1/(1 - v_s^2) makes the integrands non-polynomial, neither rule is converged; the
    panel rule's error against the 80-point rule is at most the single rule's (x 1.5: the two errors are of one
    size at v_s^2 = 0.1, ~1e-10; at 0.8 the panels are several times better, e.g. 1e-3 vs 5e-3 here)."""
    scene = high_fidelity(load_scene(name))
    tab = quadrature_tables(modes_of(scene, 6))
    new, old = mechanics_function(scene, tab, True), mechanics_function(scene, tab, False)
    ref = mechanics_function(scene, quadrature_tables(modes_of(scene, 6), 80), False)
    xs = states(tab, np.random.default_rng(2), slope_sq)
    e_new, e_old = relative_error(new, ref, xs), relative_error(old, ref, xs)
    assert e_new <= max(1.5 * e_old, 1e-11)


def single_rule_model(scene) -> dynamics.Model:
    """The high-fidelity scene's Model with NLX on the single n_g-point rule (the form before the panels)."""
    return dynamics.build_model(scene, form="single-rule")


def test_short_high_fidelity_run_tip_is_the_same():
    """The first 0.3 s of em-Ke0.2's rigid cycloid (45 deg in 2.2 s) on its high-fidelity scene, both rules
    integrated by the same fixed-step RK4 (0.2 ms: no Jacobian to build, and the same steps, so the difference is
    the models'): the tip deflection agrees to 1e-10 m (measured 8e-17 m of a 27 mm peak)."""
    scene = load_scene("em-Ke0.2")
    hifi = high_fidelity(scene)
    signal = rigid_design(scene, make_profile("cycloidal", math.pi / 4, 2.2)).signal
    runs = [simulate(m, signal, 0.3, method="rk", max_step=2e-4) for m in (dynamics.build_model(hifi),
                                                                        single_rule_model(hifi))]
    assert all(r.success for r in runs)
    assert np.abs(runs[0]["tip_deflection"] - runs[1]["tip_deflection"]).max() <= 1e-10


@pytest.mark.slow
def test_high_fidelity_verification_is_the_same():
    """The whole verification (2T) of em-Ke0.2's rigid cycloid on the high-fidelity scene: the residual amplitude
    of both rules agrees to 1e-3 relative or 1e-10 m (the default rtol 1e-8 integrations differ by ~1e-9 m)."""
    scene = load_scene("em-Ke0.2")
    hifi = high_fidelity(scene)
    signal = rigid_design(scene, make_profile("cycloidal", math.pi / 4, 2.2)).signal
    new = verify(hifi, signal, 2.2, math.pi / 4).metrics.residual_amplitude
    traj = simulate(single_rule_model(hifi), signal, 4.4)
    old = residual_metrics(traj, 2.2, math.pi / 4, hifi).residual_amplitude
    assert abs(new - old) <= max(1e-3 * abs(old), 1e-10)
