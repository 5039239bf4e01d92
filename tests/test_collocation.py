"""Direct collocation of model.ode: tables, a solved slew's terminal conditions and limits at every collocation
point, the exported signal equal to the transcribed input, re-simulation tolerances, solver failure."""

import math

import numpy as np
import pytest

from model.errors import InputError, SolverFailed
from model.scene import load_scene
from ocp.collocation import FATROP_MAX_VARIABLES, collocation_tables, resolved_solver
from ocp.slew import optimal_slew

THETA_T, T = math.pi / 4, 2.2


@pytest.mark.parametrize("scheme", ["radau", "legendre"])
@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_collocation_tables_are_exact_for_polynomials(scheme, degree):
    """The Lagrange basis on [0, tau_1..tau_d] differentiates and integrates polynomials of degree <= d exactly."""
    tau, C, D, B = collocation_tables(degree, scheme)
    nodes = np.r_[0.0, tau]
    for n in range(degree + 1):
        values = nodes**n
        assert np.allclose(values @ C, n * tau ** max(n - 1, 0) if n else 0.0, atol=1e-10)
        assert values @ D == pytest.approx(1.0, abs=1e-10)
    assert B.sum() == pytest.approx(1.0)
    if scheme == "radau":
        assert tau[-1] == pytest.approx(1.0)


@pytest.fixture(scope="module")
def small_slew():
    """em-Ke0.2 with one mode, 45 deg in 2.2 s, current limit tightened to 7 A so that it binds."""
    scene = load_scene("em-Ke0.2").with_model(modes=1)
    return scene, optimal_slew(scene, THETA_T, T, 24.0, 7.0, K=40, max_K=160)


def test_solved_slew_meets_terminal_conditions_and_limits_at_every_point(small_slew):
    scene, res = small_slew
    c = res.collocation
    x_end = c.x[0, -1]
    from model.dynamics import build_model
    model = build_model(res.optimisation_scene)
    assert x_end[model.index("theta")] == pytest.approx(THETA_T, abs=1e-9)
    assert x_end[model.index("theta_dot")] == pytest.approx(0.0, abs=1e-9)
    if "current" in model.state_names:
        assert x_end[model.index("current")] == pytest.approx(0.0, abs=1e-9)
    assert c.u_knots[-1] == pytest.approx(0.0, abs=1e-12) and c.u_knots[0] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.abs(c.u_colloc) <= 24.0 * (1 + 1e-6))
    assert np.nanmax(np.abs(c.current_colloc)) <= 7.0 * (1 + 1e-6)
    assert np.nanmax(np.abs(c.current_knots)) <= 7.0 * (1 + 1e-6)
    assert max(np.nanmax(np.abs(c.current_colloc)), np.nanmax(np.abs(c.current_knots))) > 6.95   # binds (the rigid design needs 9.6 A)
    assert res.within_limits


def test_exported_signal_is_the_transcribed_input(small_slew):
    _, res = small_slew
    c = res.collocation
    assert res.signal.hold == "linear"
    assert np.allclose(res.signal(c.t_colloc.ravel())[:, 0], c.u_colloc.ravel(), rtol=0, atol=1e-12)
    assert np.allclose(res.signal(c.t)[:, 0], c.u_knots, atol=1e-12)


def test_resimulated_slew_within_tolerances(small_slew):
    """Re-simulated by CVODES: angle at T within 1e-3 rad, the hub comes to rest at theta_T within the verdict's
    tolerance, current peak within 1 % of the limit, residual vibration below 20 % of the rigid design's on the
    same scene (one mode, K = 40 refined to 160: 2.7 % measured). At K <= 80 the electrical pole (2 ms) is not
    resolved by the 28-55 ms intervals: without the rest row that design left the hub coasting 0.87 rad past
    theta_T (its re-simulated momentum at T), which only the rest-angle check sees."""
    from ocp.verify import angle_tolerance
    scene, res = small_slew
    v = res.verification["same"]
    assert abs(v.metrics.angle_error_T) < 1e-3
    assert abs(v.metrics.theta_rest - THETA_T) <= angle_tolerance(THETA_T, 1e-8, 1e-10)
    assert v.peak_current <= 7.0 * 1.01
    assert res.residual_fraction("same") < 0.2
    assert res.mismatch["max_abs"]["theta"] < 1e-3


def test_forced_failure_raises_solver_failed():
    scene = load_scene("em-Ke0.2").with_model(modes=1)
    with pytest.raises(SolverFailed) as info:
        optimal_slew(scene, THETA_T, T, K=20, solver="ipopt", solver_options={"max_iter": 1}, verify_result=False)
    assert info.value.iterations is not None and "Maximum" in info.value.status


def test_failed_fatrop_falls_back_to_ipopt_and_says_so():
    scene = load_scene("em-Ke0.2").with_model(modes=1)
    res = optimal_slew(scene, THETA_T, T, K=20, solver="fatrop", solver_options={"max_iter": 1},
                       verify_result=False)
    assert res.solver == "ipopt" and "fatrop failed" in res.note


def test_the_automatic_solver_is_fatrop_for_a_small_nlp_and_ipopt_for_a_large_one():
    """fatrop's CasADi interface takes ~n^2.3 to set up: "auto" hands a large NLP to Ipopt. The em-Ke0.2 1-mode
    NLP has 24 variables an interval: 407 at K = 20, about 7,200 at K = 300 (the threshold lies between)."""
    assert resolved_solver("auto", FATROP_MAX_VARIABLES) == "fatrop"
    assert resolved_solver("auto", FATROP_MAX_VARIABLES + 1) == "ipopt"
    assert resolved_solver("fatrop", 10**6) == "fatrop" and resolved_solver("ipopt", 10) == "ipopt"
    scene = load_scene("em-Ke0.2").with_model(modes=1)
    small = optimal_slew(scene, THETA_T, T, K=20, verify_result=False, refine=False)
    large = optimal_slew(scene, THETA_T, T, K=300, verify_result=False, refine=False)
    assert (small.solver, large.solver) == ("fatrop", "ipopt")
    assert small.collocation.w_opt.size <= FATROP_MAX_VARIABLES < large.collocation.w_opt.size
    with pytest.raises(InputError, match="solver = 'snopt'"):
        resolved_solver("snopt", 10)
    with pytest.raises(InputError, match="named solver"):
        optimal_slew(scene, THETA_T, T, K=20, solver_options={"max_iter": 1}, verify_result=False)


def test_zoh_hold_exports_a_zoh_signal():
    scene = load_scene("em-Ke0.2").with_model(modes=1, inductance=False)
    res = optimal_slew(scene, THETA_T, T, K=30, hold="zoh", verify_result=False)
    c = res.collocation
    assert res.signal.hold == "zoh"
    mid = (c.t[:-1] + c.t[1:]) / 2
    assert np.allclose(res.signal(mid)[:, 0], c.u_knots)
    assert res.signal(T + 0.1)[0, 0] == 0.0


@pytest.mark.slow
def test_ipopt_and_fatrop_reach_the_same_optimum_on_the_flexible_root():
    """em-Ke0.2 with 3 modes, K = 100: with MUMPS's default pivoting Ipopt regularised the Hessian at every
    iteration and ran out of 300 iterations here. Both solvers must now converge fully (not 'acceptable') to the
    same optimum. Objective tolerance 1e-5 relative: the two solvers' converged objectives differed by 5.2e-7
    (both stop at tol 1e-8 on the dual infeasibility, not on the objective), while the 'acceptable' point that
    Ipopt's adaptive barrier returned under the old pivoting was 2.3e-3 above the optimum: 1e-5 leaves 20x
    margin on the first, 230x on the second."""
    scene = load_scene("em-Ke0.2").with_model(modes=3)
    runs = {solver: optimal_slew(scene, THETA_T, T, 24.0, 10.0, K=100, solver=solver, verify_result=False,
                                 compiled=False, fatrop_time_cap=None) for solver in ("ipopt", "fatrop")}
    for solver, res in runs.items():
        assert res.solver == solver and res.status == "Solve_Succeeded", (solver, res.status, res.note)
        assert res.iterations < 50
    assert runs["ipopt"].objective == pytest.approx(runs["fatrop"].objective, rel=1e-5)
