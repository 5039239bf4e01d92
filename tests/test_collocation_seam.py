"""The typed seam between the slew and its NLP (ocp.transcription, ocp.collocation): named parameter slices, each
constraint row emitted once with its bounds, the refinement meshes, and infeasibility told by a typed outcome."""

import math

import numpy as np
import pytest

from model.dynamics import build_model
from model.errors import InfeasibleSlew
from model.scene import load_scene
from ocp.collocation import NLPInfeasible, Outcome, SolverRun
from ocp.slew import refinement_meshes, optimal_slew
from ocp.transcription import EQ, Options, Scaling, SlewRequest, Transcription


@pytest.fixture(scope="module")
def tr():
    """A 1-mode voltage-driven transcription with the state-bound rows (every row kind), K = 3, degree 2."""
    model = build_model(load_scene("em-Ke0.2").with_model(modes=1))
    return Transcription((model,), Options(K=3, degree=2, scheme="legendre", state_bounds=True, compiled=False))


def test_parameters_land_in_their_named_slices(tr):
    request = SlewRequest(T=2.2, theta_T=-0.5, umax=24.0, imax=10.0, thd_max=3.0, tip_max=0.02)
    scaling = Scaling(np.arange(1.0, tr.nx + 1), 24.0, 10.0, 1e-3)
    p = tr.models[0].p
    P = tr.parameters(request, scaling, [p], {"kink": 1e-7})
    named = tr.layout.unpack(P)
    assert P.shape == (tr.n_par,) and tr.layout.size == tr.n_par
    assert (named["T"], named["theta_T"], named["E_ref"], named["w_kink"]) == (2.2, -0.5, 1e-3, 1e-7)
    assert np.array_equal(named["p0"], p) and np.array_equal(named["xscale"], scaling.xscale)
    assert (named["tip_scale"], named["thd_scale"], named["h"]) == (0.02, 3.0, 1 / 3)
    assert named["objective_scale"] == tr.objective_scale
    # the slices tile P exactly once
    covered = np.concatenate([np.arange(s.start, s.stop) for _, s in tr.layout.slices])
    assert np.array_equal(covered, np.arange(tr.n_par))


def test_every_row_has_its_bounds_and_the_limits_scale_as_the_rows(tr):
    """The bounds and fatrop's equality flags come from the rows' kinds: one per row of the NLP's g. Per stage the
    current is bounded at the knot and the d = 2 points (3 rows), theta_dot and the tip as well, and the input at
    the d points; each at +-limit / scale of its row."""
    request = SlewRequest(T=2.2, theta_T=0.5, umax=24.0, imax=10.0, thd_max=3.0, tip_max=0.02)
    scaling = Scaling(np.ones(tr.nx), 12.0, 5.0, 1.0)
    lbx, ubx, lbg, ubg = tr.bounds(request, scaling)
    n_g = tr.nlp["g"].numel()
    assert lbg.shape == ubg.shape == (n_g,) and len(tr.equality) == n_g
    kinds = np.array(tr.stage_kinds * tr.K + tr.term_kinds)
    assert np.array_equal(np.array(tr.equality), kinds == EQ)
    per_stage = {k: tr.stage_kinds.count(k) for k in ("imax", "thd_max", "tip_max", "umax")}
    assert per_stage == {"imax": 3, "thd_max": 3, "tip_max": 3, "umax": 2}
    for kind, bound in (("imax", 10.0 / 5.0), ("umax", 24.0 / 12.0), ("thd_max", 1.0), ("tip_max", 1.0)):
        assert np.all(ubg[kinds == kind] == bound) and np.all(lbg[kinds == kind] == -bound), kind
    assert np.all(lbg[kinds == EQ] == 0) and np.all(ubg[kinds == EQ] == 0)
    theta = tr.state_names.index("theta")
    assert lbx[tr.K * (tr.nz + tr.nw) + theta] == ubx[tr.K * (tr.nz + tr.nw) + theta] == 0.5   # theta_T / scale


def test_refinement_meshes_double_K_then_raise_the_degree():
    assert refinement_meshes(60, 3, 400) == [(60, 3), (120, 3), (240, 3), (240, 4), (240, 5)]
    assert refinement_meshes(500, 3, 400) == [(500, 3), (500, 4), (500, 5)]
    assert refinement_meshes(100, 5, 400) == [(100, 5), (200, 5), (400, 5)]


def test_the_default_scene_resolves_its_first_two_modes_within_the_default_mesh():
    """The main job's scene: its 16 and 48 Hz coupled modes over 4 s need K = 490 at degree 5 (``intervals_for``:
    1,250 at degree 3, 620 at 4), within MAX_K, so its optimal slew is not reported under-resolved (it was with
    MAX_K = 400). Checked on the rule's two conditions, recomputed here: 490 is the first K (in steps of 10) at
    which omega h < 2.5 for the 48 Hz mode (one branch of the stability function's argument), and the phase
    error of both modes over T is then 1e-3 rad, within the rule's 1e-2."""
    from ocp.collocation import MAX_K, coupled_frequencies, default_mesh, oscillator_errors
    scene = load_scene("em-cantilever")
    assert default_mesh(scene, 4.0) == (490, 5, True) and 490 <= MAX_K
    omegas = coupled_frequencies(build_model(scene))[:2]
    assert max(omegas) * 4.0 / 490 < 2.5 <= max(omegas) * 4.0 / 480
    assert max(w * 4.0 * sum(oscillator_errors(w * 4.0 / 490, 5, "legendre")) for w in omegas) <= 1e-2


def test_only_full_convergence_is_solved_and_infeasibility_is_its_own_outcome():
    def outcome(status):
        return SolverRun(status, 0, None, np.nan).outcome
    assert outcome("Solve_Succeeded") is Outcome.SOLVED
    assert outcome("Infeasible_Problem_Detected") is Outcome.INFEASIBLE
    assert outcome("Solved_To_Acceptable_Level") is Outcome.FAILED
    assert outcome("Maximum_Iterations_Exceeded") is Outcome.FAILED


def test_an_infeasible_nlp_is_told_by_its_outcome():
    """|theta_dot| <= 0.2 rad/s cannot turn 45 deg in 3 s (the mean rate is 0.26 rad/s), while the limits alone
    can (the rigid-body bound is 1.7 s): Ipopt reports the NLP infeasible (~3 s at K = 20), which is an
    NLPInfeasible, and an InfeasibleSlew when the request asks for it."""
    scene = load_scene("em-Ke0.2").with_model(modes=1, inductance=False)
    kw = dict(K=20, solver="ipopt", theta_dot_max=0.2, verify_result=False, compiled=False)
    with pytest.raises(NLPInfeasible) as info:
        optimal_slew(scene, math.pi / 4, 3.0, 24.0, 10.0, raise_infeasible=False, **kw)
    assert info.value.status == "Infeasible_Problem_Detected"
    with pytest.raises(InfeasibleSlew) as refused:
        optimal_slew(scene, math.pi / 4, 3.0, 24.0, 10.0, **kw)
    # the message names the bound that makes it infeasible and quotes no time that ignores it (the minimum time
    # under vmax and imax alone, 1.7 s, is no feasible time here)
    assert "|theta_dot| <= 0.2 rad/s" in str(refused.value) and "shortest feasible time" not in str(refused.value)
    assert refused.value.shortest_time is None
    with pytest.raises(InfeasibleSlew, match=r"at least 1\.[67]\d* s under vmax and imax alone") as below:
        optimal_slew(scene, math.pi / 4, 1.0, 24.0, 10.0, **kw)     # below the rigid-body bound as well
    assert below.value.shortest_time is None
