"""The stage-wise NLP derivatives (ocp.stagewise) equal CasADi's own automatic derivatives of the same NLP.

Both sides are exact AD of the same expressions evaluated in a different order, so they agree to rounding:
the tolerance 1e-9 relative to the largest entry is far above accumulated rounding (~1e-13 here) and far below
any structural error (a misplaced or missing block is O(1) of its entries).
"""

import numpy as np
import pytest
import casadi as ca

from model.compiled import compiler
from model.dynamics import build_model
from model.scene import load_scene
from ocp.transcription import Options, Transcription

RTOL = 1e-9


def _reference(tr: Transcription):
    """CasADi's automatic derivatives of the NLP written with the (SX, differentiable) stage Functions."""
    X, Pm = tr.nlp["x"], tr.nlp["p"]
    K, nz, nw = tr.K, tr.nz, tr.nw
    W = ca.reshape(X[:K * (nz + nw)], nz + nw, K)
    zK = X[K * (nz + nw):]
    G, Ls = tr.stage.map(K)(W[:nz, :], W[nz:, :], ca.horzcat(W[:nz, 1:], zK), ca.repmat(Pm, 1, K))
    gK, LK, _ = tr.terminal(zK, Pm)
    f, g = ca.sum2(Ls) + LK, ca.vertcat(ca.vec(G), gK)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
    H = ca.hessian(lam_f * f + ca.dot(lam_g, g), X)[0]
    grad_lag = ca.gradient(lam_f * f + ca.dot(lam_g, g), X)
    return ca.Function("ref", [X, Pm, lam_f, lam_g],
                       [f, g, ca.gradient(f, X), ca.jacobian(g, X), H, grad_lag,
                        ca.gradient(lam_f * f + ca.dot(lam_g, g), Pm)])


def _close(a, b):
    a, b = np.asarray(ca.DM(a).full()), np.asarray(ca.DM(b).full())
    scale = max(np.abs(b).max(), 1e-300)
    assert a.shape == b.shape
    assert np.abs(a - b).max() <= RTOL * scale


@pytest.mark.parametrize("case", [
    dict(scene="em-Ke0.2", modes=1, opts=dict(K=4, degree=2, scheme="legendre")),
    dict(scene="em-Ke0.2", modes=2, opts=dict(K=3, degree=3, scheme="radau", hold="zoh", free_time=True)),
    dict(scene="jsv-3m", modes=1, opts=dict(K=3, degree=1, scheme="legendre", state_bounds=True)),
    dict(scene="em-Ke0.2", modes=1, robust=True, opts=dict(K=3, degree=2, scheme="legendre", worst_case=True)),
    # samples of two model structures (a payload changes the mode shapes): two point blocks
    dict(scene="em-Ke0.2", modes=1, robust="payload.mass", opts=dict(K=3, degree=2, scheme="legendre",
                                                                     worst_case=True, free_time=True)),
    # the same samples on the nominal's modes (``ocp.slew_setup.sample_models``): one structure, one point block
    dict(scene="em-Ke0.2", modes=1, robust="payload.mass", basis=True,
         opts=dict(K=3, degree=2, scheme="legendre", worst_case=True)),
])
def test_stagewise_derivatives_equal_casadi_ad(case):
    scene = load_scene(case["scene"]).with_model(modes=case["modes"])
    basis = scene if case.get("basis") else None
    models = [build_model(scene, basis=basis)]
    if case.get("robust") is True:
        models.append(build_model(scene.replace("arm.EI", 1.1 * scene.arm.EI)))
    elif case.get("robust"):
        models.append(build_model(scene.replace(case["robust"], 0.05), basis=basis))
    tr = Transcription(tuple(models), Options(**case["opts"], compiled=False))
    points = [b for b in tr.blocks.blocks if b.fn.name() == "point"]
    assert len(points) == (2 if isinstance(case.get("robust"), str) and basis is None else 1)
    ref = _reference(tr)
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, tr.n_var)
    p = np.abs(rng.uniform(0.5, 2.0, tr.n_par))
    lam_f, lam_g = 0.7, rng.uniform(-1, 1, ref.size1_in(3))
    f, g, grad_f, jac, hess, grad_x, grad_p = ref(x, p, lam_f, lam_g)
    for name in ("ipopt", "fatrop"):
        fns = tr.derivatives[name]
        g1, J = fns["nlp_jac_g"](x, p)
        _close(g1, g)
        _close(J, jac)
        f2, g2, gx, gp = fns["nlp_grad"](x, p, lam_f, lam_g)
        _close(f2, f)
        _close(gx, grad_x)
        _close(gp, grad_p)
    ipopt, fatrop = tr.derivatives["ipopt"], tr.derivatives["fatrop"]
    f3, gf = ipopt["nlp_grad_f"](x, p)
    _close(f3, f)
    _close(gf, grad_f)
    _close(fatrop["nlp_grad_f"](x, p), grad_f)
    _close(ipopt["nlp_hess_l"](x, p, lam_f, lam_g), ca.triu(ca.DM(hess)))
    gx2, H = fatrop["nlp_hess_l"](x, p, lam_f, lam_g)
    _close(gx2, grad_x)
    _close(H, hess)


@pytest.mark.skipif(compiler() is None, reason="no C compiler for the compiled stage Functions")
def test_compiled_stage_functions_equal_the_virtual_machine():
    """The compiled C (model.compiled) evaluates the same stage derivatives as CasADi's virtual machine."""
    scene = load_scene("em-Ke0.2").with_model(modes=1)
    opts = dict(K=3, degree=1, scheme="legendre")
    vm = Transcription((build_model(scene),), Options(**opts, compiled=False))
    cc = Transcription((build_model(scene),), Options(**opts, compiled=True))
    rng = np.random.default_rng(2)
    x, p = rng.uniform(-1, 1, vm.n_var), rng.uniform(0.5, 2.0, vm.n_par)
    lam_g = rng.uniform(-1, 1, vm.derivatives["fatrop"]["nlp_jac_g"].size1_out(0))
    for name in ("nlp_jac_g", "nlp_grad_f"):
        for a, b in zip(cc.derivatives["ipopt"][name](x, p), vm.derivatives["ipopt"][name](x, p)):
            _close(a, b)
    for a, b in zip(cc.derivatives["fatrop"]["nlp_hess_l"](x, p, 0.3, lam_g),
                    vm.derivatives["fatrop"]["nlp_hess_l"](x, p, 0.3, lam_g)):
        _close(a, b)


def test_implicit_and_explicit_collocation_reach_the_same_optimum():
    """Collocating M(q) a = f (``Options.implicit``) instead of the ode's a = M(q)^-1 f changes the rows but not
    their roots: both NLPs have the same optimum. Ipopt stops both within tol 1e-8 of it (they agree to ~1e-14
    here: the same Newton steps in other coordinates); 1e-9 and 1e-7 of the peak input leave room for a
    different last iterate, while a wrong mass matrix or a mis-scaled row moves the optimum by O(1)."""
    import math
    from ocp.collocation import solve
    from ocp.slew_setup import rigid_reference
    from ocp.transcription import SlewRequest, transcribe
    model = build_model(load_scene("em-Ke0.2").with_model(modes=2))
    request = SlewRequest(2.5, math.pi / 4, 24.0, 10.0)
    out = {}
    for implicit in (False, True):
        tr = transcribe(model, Options(K=30, degree=3, scheme="legendre", compiled=False, implicit=implicit))
        ref = rigid_reference((model,), request, tr)
        out[implicit] = solve(tr, request, ref.scaling, [model.p], tr.pack_guess(ref.xk, ref.xc, ref.u),
                              solver="ipopt")
    a, b = out[False], out[True]
    assert abs(a.objective - b.objective) <= 1e-9 * abs(a.objective)
    u_a, u_b = a.signal.values.ravel(), b.signal.values.ravel()
    assert np.abs(u_a - u_b).max() <= 1e-7 * np.abs(u_a).max()


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_auto_compiles_a_mid_sized_block_quickly_and_equal_to_the_virtual_machine(tmp_path, monkeypatch):
    """compiled="auto" leaves a block of fewer than COMPILE_QUICK_MIN_INSTANCES instances to the virtual machine;
    from there on (here lowered to the 8 point instances of K = 4, degree 2) it compiles it with QUICK_FLAGS into the
    cache, and only it (not the smaller blocks, not the terminal); the NLP evaluates exactly what the virtual
    machine does (-O0 keeps the generated C's order of operations: equal to the bit here)."""
    from model.compiled import library_path
    from ocp import stagewise
    monkeypatch.setenv("FLEXARM_CACHE", str(tmp_path))
    model = build_model(load_scene("em-Ke0.2").with_model(modes=1))
    opts = dict(K=4, degree=2, scheme="legendre")
    vm = Transcription((model,), Options(**opts, compiled="auto"))
    assert not list(tmp_path.glob("*.so"))
    monkeypatch.setattr(stagewise, "COMPILE_QUICK_MIN_INSTANCES", 8)
    quick = Transcription((model,), Options(**opts, compiled="auto"))
    libraries = list(tmp_path.glob("*.so"))
    point = next(b.fn for b in quick.blocks.blocks if b.fn.name() == "point")
    assert libraries == [library_path(stagewise.block_functions(point)[0], stagewise.QUICK_FLAGS)]
    rng = np.random.default_rng(3)
    x, p = rng.uniform(-1, 1, vm.n_var), rng.uniform(0.5, 2.0, vm.n_par)
    lam_g = rng.uniform(-1, 1, vm.derivatives["fatrop"]["nlp_jac_g"].size1_out(0))
    for a, b in zip(quick.derivatives["fatrop"]["nlp_hess_l"](x, p, 0.3, lam_g),
                    vm.derivatives["fatrop"]["nlp_hess_l"](x, p, 0.3, lam_g)):
        assert np.array_equal(ca.DM(a).full(), ca.DM(b).full())
