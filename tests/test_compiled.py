"""The compiled right-hand side is the same function as CasADi's virtual machine evaluates."""

import sys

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


def test_auto_takes_a_cached_library_and_compiles_nothing(small_model, tmp_path):
    """``compiled="auto"`` below AUTO_COMPILE_INSTRUCTIONS: the virtual machine until the right-hand side's library
    with its Jacobian is in the cache (asking compiles nothing), then that library. The runs with "auto" and with
    True are then the same computation, equal to the bit (this LIN model's VM run differs from the compiled one by
    round-off, ~1e-9: the equality shows which path "auto" took)."""
    from model.compiled import is_cached
    from model.simulate import auto_compiled
    ode = small_model.ode
    assert not is_cached(ode) and auto_compiled(ode) is False
    assert not list(tmp_path.glob("*.so"))
    compiled(ode)
    assert is_cached(ode) and auto_compiled(ode) is True
    signal = DriveSignal([0.0, 0.5, 1.0], [0.0, 2.0, 0.0])
    a = simulate(small_model, signal, 2.0, compiled=True)
    b = simulate(small_model, signal, 2.0, compiled="auto")
    np.testing.assert_array_equal(a.x, b.x)


def test_a_large_output_is_compiled_with_the_right_hand_side(small_model, tmp_path, monkeypatch):
    """An output Function above AUTO_COMPILE_INSTRUCTIONS (here the threshold is lowered to 0) is compiled alone
    when the right-hand side is, and gives the virtual machine's outputs at the run's states (the same expression
    graph in C: a few ulps)."""
    from model.compiled import library_path
    from model.simulate import map_outputs
    # sys.modules: the package exports the function simulate under the module's name
    monkeypatch.setattr(sys.modules["model.simulate"], "AUTO_COMPILE_INSTRUCTIONS", 0)
    traj = simulate(small_model, DriveSignal([0.0, 0.5, 1.0], [0.0, 2.0, 0.0]), 2.0, compiled=True)
    assert library_path((small_model.output,)).exists()
    vm = map_outputs(small_model.output, traj.x, traj.u, small_model.p)
    np.testing.assert_allclose(traj.y, vm, rtol=1e-12, atol=1e-12 * np.abs(vm).max())


def test_processes_asking_for_one_library_at_once_compile_it_once(small_model, tmp_path, monkeypatch):
    """Forked jobs that ask for the same uncompiled library at once: one compiles it, the other waits for it (the
    lock) and loads it; both evaluate the same function."""
    import time
    from model.compiled import compiled_alone
    from ocp.parallel import fork_map
    compiled_module = sys.modules["model.compiled"]
    builds, real = tmp_path / "builds.txt", compiled_module._build

    def counted(*args):
        with open(builds, "a") as fh:
            fh.write("x")
        time.sleep(0.5)                                 # hold the lock while the other process asks
        real(*args)
    monkeypatch.setattr(compiled_module, "_build", counted)
    x = np.linspace(0.1, 0.5, small_model.nx)
    out = fork_map(lambda _: np.array(compiled_alone(small_model.ode)(x, 0.3, small_model.p)).ravel(), range(2),
                   workers=2)
    assert builds.read_text() == "x"
    np.testing.assert_array_equal(out[0], out[1])


def test_compile_ahead_compiles_what_simulate_then_loads(small_model, monkeypatch):
    """``compile_ahead`` leaves in the cache every library ``simulate`` with the same ``compiled`` loads: the run
    after it compiles nothing (a build would raise here)."""
    from model.simulate import compile_ahead
    compile_ahead(small_model, compiled=True)

    def no_build(*args):
        raise AssertionError("simulate compiled a library that compile_ahead did not")
    monkeypatch.setattr(sys.modules["model.compiled"], "_build", no_build)
    assert simulate(small_model, DriveSignal([0.0, 0.5, 1.0], [0.0, 2.0, 0.0]), 2.0, compiled=True).success


@pytest.mark.skipif(compiler() is None, reason="no C compiler")
def test_cached_only_loads_a_cached_library_and_refuses_to_compile_one(small_model, tmp_path):
    """Within ``cached_only`` an uncached library raises NotCached and nothing is built; a cached one loads."""
    from model.compiled import NotCached, cached_only, compiled_alone
    with cached_only():
        with pytest.raises(NotCached):
            compiled_alone(small_model.ode)
    assert not list(tmp_path.rglob("*.so"))
    compiled_alone(small_model.ode)
    with cached_only():
        assert compiled_alone(small_model.ode).name() == small_model.ode.name()
    with pytest.raises(NotCached):                      # the flag is the context's, restored after an error too
        with cached_only():
            compiled(small_model.ode)
    compiled(small_model.ode)
