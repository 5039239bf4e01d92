"""The input regularisation of the slew NLP (ocp.transcription) and the defaults of ocp.slew that use it.

The kink penalty sum_k (s~_k - s~_{k-1})^2 / h^3 is the discrete int_0^1 (d^2u~/dtau^2)^2 dtau of the
piecewise-linear input, the kinks at tau = 0 (from rest) and tau = 1 (to the zero input after T) included; the
slope penalty sum_k s~_k^2 / h is int_0^1 (du~/dtau)^2 dtau exactly. Both are checked against closed-form
integrals of a smooth input, through the transcription's own stage and terminal Functions.
"""

import math

import numpy as np
import pytest

from model.dynamics import build_model
from model.scene import load_scene
from ocp.transcription import Options, Scaling, SlewRequest, transcribe
from ocp.slew import DEFAULT_WEIGHTS


def _regularisation(hold: str, K: int, u_of_tau, weights: dict) -> float:
    """The objective (unscaled) of the input u_of_tau(tau) on a 1-mode em-Ke0.2 transcription, zero states,
    with only the given weights nonzero (the vibration term off)."""
    model = build_model(load_scene("em-Ke0.2").with_model(modes=1))
    tr = transcribe(model, Options(K=K, degree=2, scheme="legendre", hold=hold, compiled=False))
    tau = np.linspace(0.0, 1.0, K + 1)
    u = u_of_tau(tau) if hold == "linear" else u_of_tau((tau[:-1] + tau[1:]) / 2)
    v = tr.pack_guess(np.zeros((1, K + 1, tr.nx)), np.zeros((1, K, tr.d, tr.nx)), u)
    w = {"vib": 0.0, "smooth": 0.0, "copper": 0.0, "time": 0.0, "kink": 0.0, **weights}
    P = tr.parameters(SlewRequest(T=1.0, theta_T=1.0), Scaling(np.ones(tr.nx), 1.0, 1.0, 1.0), [model.p], w)
    n = tr.nz + tr.nw
    total = sum(float(tr.stage(v[k * n:k * n + tr.nz], v[k * n + tr.nz:(k + 1) * n],
                               v[(k + 1) * n:(k + 1) * n + tr.nz], P)[1]) for k in range(K))
    total += float(tr.terminal(v[K * n:], P)[1])
    return total / tr.objective_scale


def _bump(tau):
    """u~ = sin^3(pi tau): zero value, slope and curvature at both ends (so no end kink and no half-cell end error
    of the sum); int u'^2 = 9 pi^2 / 16, int u''^2 = 45 pi^4 / 16 (averages of sin^2n over a period)."""
    return np.sin(np.pi * tau) ** 3


@pytest.mark.parametrize("hold", ["linear", "zoh"])
def test_kink_penalty_is_the_integral_of_the_squared_second_derivative(hold):
    """K = 200: the second difference of samples of a smooth u has a relative error O((3 pi h)^2 / 12) ~ 2e-4 (the
    midpoint samples of zoh the same order), so 2e-3 tolerates it and still fails for a wrong power of h."""
    assert _regularisation(hold, 200, _bump, {"kink": 1.0}) == pytest.approx(45 * math.pi ** 4 / 16, rel=2e-3)


def test_kink_penalty_counts_the_kinks_at_both_ends():
    """u~ = sin(pi tau) leaves rest with slope pi and returns with slope -pi: the end kinks add (pi h)^2 / h^3
    twice to int u''^2 = pi^4 / 2, i.e. 2 pi^2 K = 3948 at K = 200 against 48.7 of the interior."""
    K = 200
    value = _regularisation("linear", K, lambda t: np.sin(np.pi * t), {"kink": 1.0})
    ends = 2 * (math.pi / K) ** 2 * K ** 3
    assert value == pytest.approx(math.pi ** 4 / 2 + ends, rel=2e-3)


def test_slope_penalty_is_unchanged():
    """The slope penalty of the linear hold is int (du~/dtau)^2 exactly for the interpolant; against the smooth
    integral the interpolation error is O(h^2) ~ 1e-4 at K = 200."""
    assert _regularisation("linear", 200, _bump, {"smooth": 1.0}) == pytest.approx(9 * math.pi ** 2 / 16, rel=1e-3)


def test_default_weights_penalise_kinks():
    """The default objective regularises the input by its kinks (ocp.slew.DEFAULT_WEIGHTS documents why)."""
    assert DEFAULT_WEIGHTS["kink"] > 0 and DEFAULT_WEIGHTS["vib"] == 1.0


@pytest.mark.slow
def test_kink_penalty_leaves_the_modes_the_model_misplaces_unexcited():
    """The mechanism on a truncation error large enough to see in one cheap simulation: optimised on em-cantilever
    with 2 modes (its mode 2 at 52.6 Hz), re-simulated on the 3-mode preset (mode 2 at 48.2 Hz). Without the kink
    penalty the optimum cancels mode 2 by timing at the wrong frequency and leaves more than ZVD does; with the
    default weights it leaves less than ZVD (which is smooth and never relies on mode 2). Same request, mesh and
    solver on both sides (the assertion message gives the three residuals). Passes with kink 1e-6 and 1e-7.
    ~3 min on 2 loaded cores: two degree-5, K = 400 solves."""
    truth = load_scene("em-cantilever")
    scene = truth.with_model(modes=2)
    theta_T, T = math.pi / 4, 4.0
    from ocp.baselines import baselines
    from ocp.slew import optimal_slew
    from ocp.verify import verify

    def residual(signal):
        return verify(truth, signal, T, theta_T).metrics.residual_amplitude

    kw = dict(refine=False, verify_result=False)
    r_default = residual(optimal_slew(scene, theta_T, T, 24.0, 10.0, **kw).signal)
    r_no_kink = residual(optimal_slew(scene, theta_T, T, 24.0, 10.0, weights={"kink": 0.0}, **kw).signal)
    r_zvd = residual(baselines(scene, theta_T, T, 24.0, 10.0)["zvd"].signal)
    assert r_default < r_zvd < r_no_kink, (r_default, r_zvd, r_no_kink)
