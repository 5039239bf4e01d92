"""The compiled right-hand side is the same function as CasADi's virtual machine evaluates."""

import numpy as np
import pytest

from model.compiled import compiled, compiler
from model.dynamics import build_model
from model.scene import load_scene
from model.simulate import DriveSignal, simulate

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler on this machine")


@pytest.fixture()
def small_model(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXARM_CACHE", str(tmp_path))
    # LIN, one mode: the smallest flexible graph, so the compile takes well under a second
    return build_model(load_scene("em-Ke0.2").with_model(modes=1, shortening="none"))


def test_compiled_ode_and_jacobian_equal_the_virtual_machine(small_model):
    fast = compiled(small_model.ode)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.normal(size=small_model.nx)
        u = rng.normal()
        # same expression graph in C (double precision): agreement to a few ulps of the largest term
        np.testing.assert_allclose(np.array(fast(x, u, small_model.p)), np.array(small_model.ode(x, u, small_model.p)),
                                   rtol=1e-12, atol=1e-12)
        jac_fast = fast.jacobian()(x, u, small_model.p, 0)
        jac_vm = small_model.ode.jacobian()(x, u, small_model.p, 0)
        for a, b in zip(jac_fast, jac_vm):
            np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)


def test_compiled_library_is_cached_on_disk(small_model, tmp_path):
    compiled(small_model.ode)
    libraries = list(tmp_path.glob("*.so"))
    assert len(libraries) == 1
    compiled(small_model.ode)
    assert list(tmp_path.glob("*.so")) == libraries


def test_compiled_simulation_matches(small_model):
    signal = DriveSignal([0.0, 0.5, 1.0, 1.0], [0.0, 2.0, 2.0, 0.0])
    a = simulate(small_model, signal, 2.0, rtol=1e-10, atol=1e-12)
    b = simulate(small_model, signal, 2.0, rtol=1e-10, atol=1e-12, compiled=True)
    assert a.success and b.success
    # same right-hand side and tolerances, but round-off changes the step sequence: the runs differ by their
    # global errors, ~rtol per step accumulated over ~4000 steps (1e-8 relative seen); 1e-7 leaves a margin
    np.testing.assert_allclose(b["tip_deflection"], a["tip_deflection"], atol=1e-7 * np.abs(a["tip_deflection"]).max())


def test_the_cache_key_changes_with_the_casadi_version_and_the_compiler_flags(small_model, monkeypatch):
    """A library serialised by one CasADi version does not load in another, and other flags make other code: both
    are part of the cached library's name (no compiling here: only the key)."""
    import casadi
    from model.compiled import library_path
    fns = (small_model.ode,)
    base = library_path(fns, ("-O1",))
    assert library_path(fns, ("-O1",)) == base                    # deterministic
    assert library_path(fns, ("-O2",)) != base
    monkeypatch.setattr(casadi, "__version__", casadi.__version__ + ".other")
    assert library_path(fns, ("-O1",)) != base


def test_the_ode_compiled_alone_simulates_what_the_virtual_machine_does(small_model):
    """``compiled="ode"``: the right-hand side alone in C, its Jacobian by finite differences (what the integrator's
    Newton iteration needs). Same function to a few ulps; the same run to the integration tolerance (rtol 1e-8: the
    two runs take different steps, and a global error of ~10 rtol is what CVODES's local control gives: tip
    deflections agree to 1e-6 of their peak, observed 1.1e-7)."""
    from model.compiled import compiled_alone
    fast = compiled_alone(small_model.ode)
    x = np.random.default_rng(2).normal(size=small_model.nx)
    np.testing.assert_allclose(np.array(fast(x, 0.3, small_model.p)), np.array(small_model.ode(x, 0.3, small_model.p)),
                               rtol=1e-12, atol=1e-12)
    signal = DriveSignal(np.array([0.0, 0.5, 1.0]), np.array([0.0, 2.0, 0.0]))
    vm = simulate(small_model, signal, 2.0)
    alone = simulate(small_model, signal, 2.0, compiled="ode")
    peak = np.max(np.abs(vm["tip_deflection"]))
    np.testing.assert_allclose(alone["tip_deflection"], vm["tip_deflection"], rtol=0, atol=1e-6 * peak)
