"""The polynomial modal form (model.modal_form) against the quadrature form (model.lagrangian), the reference.

Both forms build the same Lagrangian on the same quadrature tables: one evaluates the sums node by node, the other
expanded into monomials of q, q_dot, theta_dot once. So they must agree to round-off in everything a model gives:
the ode, every output (energy, angular momentum, tip deflection and shortening, ...) and the linearisation
(M0, K0), at any state, on every preset and polynomial level, for N = 1..8.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from model.dynamics import build_model
from model.errors import SceneError
from model.lagrangian import energies
from model.modal_form import MODAL_MAX_MODES, Polynomial, modal_energies, preferred_form
from model.modes import quadrature_tables
from model.scene import load_scene, preset_names

LEVELS = {"LIN0": dict(shortening="none", linearized=True), "LIN": dict(shortening="none"),
          "NL4": dict(shortening="quartic")}

# Tolerance 1e-12 relative to the largest entry of each compared vector: the two forms are the same finite sums in
# a different order (node by node vs. collapsed monomials, ~1e3 terms), so they differ by round-off, ~1e-16 times
# the number of terms times the conditioning of M (observed <= 1e-13). The states are large on purpose (slopes up
# to 0.4, where q^8 ~ 1e-4 of q^0): a missing or wrong coefficient of even the highest-degree terms of NL4 (the
# degree-8 shortening-squared remainder, relative ~1e-7 there) fails by orders of magnitude.
RTOL = 1e-12


def random_states(model, rng, count: int, slope: float = 0.4):
    """Random states: q in a random direction scaled so that max |v_s| over the nodes is `slope`, q_dot so that
    max |v_s_dot| is 10 slope [1/s]; |theta| <= 3 rad, |theta_dot| <= 3 rad/s, |current| <= 5 A."""
    tab = quadrature_tables(model.modes)
    N, names = model.n_modes, model.state_names
    out = []
    for _ in range(count):
        x = np.zeros(model.nx)
        q, qd = rng.normal(size=N), rng.normal(size=N)
        q *= slope / np.abs(tab.dphi @ q).max()
        qd *= 10 * slope / np.abs(tab.dphi @ qd).max()
        x[[names.index(f"q{k + 1}") for k in range(N)]] = q
        x[[names.index(f"q{k + 1}_dot") for k in range(N)]] = qd
        for name, bound in (("theta", 3.0), ("theta_dot", 3.0), ("current", 5.0)):
            if name in names:
                x[names.index(name)] = rng.uniform(-bound, bound)
        out.append(x)
    return out


def assert_close(a, b, what):
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    scale = np.abs(b).max()
    np.testing.assert_allclose(a, b, rtol=0, atol=RTOL * scale, err_msg=what)


def check_models_agree(modal, quad, seed: int = 0):
    assert modal.state_names == quad.state_names and modal.output_names == quad.output_names
    for got, want, name in zip(modal.linearization(modal.p), quad.linearization(quad.p), ("M0", "K0")):
        assert_close(got, want, name)
    rng = np.random.default_rng(seed)
    for x in random_states(modal, rng, 4):
        u = rng.uniform(-2, 2, modal.nu)
        assert_close(modal.ode(x, u, modal.p), quad.ode(x, u, quad.p), f"ode at {x}")
        y_m, y_q = (np.array(m.output(x, u, m.p)).ravel() for m in (modal, quad))
        for k, name in enumerate(modal.output_names):     # each output on its own scale
            if np.isfinite(y_q[k]):
                assert abs(y_m[k] - y_q[k]) <= RTOL * abs(y_q[k]) + 1e-300, (name, y_m[k], y_q[k])


def check_forms_agree(scene, seed: int = 0, basis=None):
    check_models_agree(build_model(scene, form="modal", basis=basis),
                       build_model(scene, form="quadrature", basis=basis), seed)


FAST = [(name, level, N) for name in preset_names() for level in LEVELS for N in (1, 3)]
FULL = ([(name, level, N) for name in preset_names() for level in ("LIN0", "LIN") for N in (2, 4, 5, 6, 7, 8)]
        + [(name, "NL4", N) for name in preset_names() for N in (2, 4)])


def every_term_scene(N: int, level: str = "NL4"):
    """em-payload (tip mass and rotary inertia) with a root spring and an attachment angle: every term of the
    Lagrangian is present."""
    return (load_scene("em-payload").replace("root.K_e", 5.0).replace("root.attachment_deg", 30.0)
            .with_model(modes=N, **LEVELS[level]))


@pytest.mark.parametrize("name,level,N", FAST)
def test_modal_form_equals_quadrature_form(name, level, N):
    check_forms_agree(load_scene(name).with_model(modes=N, **LEVELS[level]))


@pytest.mark.slow
@pytest.mark.parametrize("name,level,N", FULL)
def test_modal_form_equals_quadrature_form_all_modes(name, level, N):
    check_forms_agree(load_scene(name).with_model(modes=N, **LEVELS[level]))


@pytest.mark.slow
@pytest.mark.parametrize("N", [5, 6])
def test_nl4_modal_form_equals_quadrature_form_many_modes(N):
    """NL4 with 5 and 6 modes (3 s and 12 s to build the modal form: ``form="auto"`` takes the quadrature there)."""
    check_forms_agree(every_term_scene(N))


@pytest.mark.slow
@pytest.mark.parametrize("N", [7, 8])
def test_nl4_modal_lagrangian_equals_quadrature_lagrangian(N):
    """With 7 and 8 modes NL4's modal equations take 0.5-1.5 min to build (86,442 terms in T for 8 modes), so the
    Lagrangian itself is compared: the polynomial T (arm and tip mass) and U against the quadrature form's at
    random states, to the same 1e-12 (the equations follow from it by the same code as for N <= 6)."""
    scene = every_term_scene(N)
    model = build_model(scene, form="quadrature")
    tab = quadrature_tables(model.modes)
    en = modal_energies(scene, tab, "NL4")
    q, qd, thd = ca.SX.sym("q", N), ca.SX.sym("qd", N), ca.SX.sym("thd")
    ref = energies(scene, tab, "NL4", q, qd, thd, scene.arm.EI, scene.hub.inertia)
    T_points = 0.5 * ca.dot(ca.DM(ref.masses), ca.sum1(ref.velocities * ref.velocities).T)
    f = ca.Function("ref", [q, qd, thd], [T_points, ref.U])
    rng = np.random.default_rng(2)
    for x in random_states(model, rng, 3):
        qv, qdv, thdv = x[1:N + 1], x[N + 2:2 * N + 2], x[N + 1]
        T_ref, U_ref = (float(v) for v in f(qv, qdv, thdv))
        z = np.r_[qv, qdv, thdv]
        ((T_poly, _),), ((U_poly, _),) = en.kinetic, en.potential    # numeric ends: one term of coefficient 1
        assert abs(value(T_poly, z) - T_ref) <= RTOL * abs(T_ref)
        assert abs(scene.arm.EI * value(U_poly, z) - U_ref) <= RTOL * abs(U_ref)


def value(p: Polynomial, z: np.ndarray):
    """A Polynomial at z (numpy)."""
    return p.coefficients.T @ np.prod(z ** p.exponents, axis=1)


@pytest.mark.parametrize("drive,coupling", [("torque", True), ("angle", True), ("torque", False)])
def test_modal_form_equals_quadrature_form_every_drive(drive, coupling):
    """The drives and the prescribed hub use the same mechanics."""
    check_forms_agree(every_term_scene(2).replace("drive.kind", drive).with_model(coupling=coupling), seed=1)


def test_auto_form_is_the_cheaper_one_and_shares_the_cache():
    """form="auto" takes the modal form up to MODAL_MAX_MODES and the quadrature form above; NLX is never
    polynomial. The chosen Function is the cached one of that form."""
    scene = load_scene("em-cantilever").with_model(modes=2)
    assert build_model(scene).ode is build_model(scene, form="modal").ode
    assert preferred_form("NL4", MODAL_MAX_MODES["NL4"]) == "modal"
    assert preferred_form("NL4", MODAL_MAX_MODES["NL4"] + 1) == "quadrature"
    assert preferred_form("NLX", 1) == "quadrature"
    nlx = scene.with_model(shortening="exact")
    assert build_model(nlx).ode is build_model(nlx, form="quadrature").ode
    with pytest.raises(SceneError, match="form"):
        build_model(nlx, form="modal")
    with pytest.raises(SceneError, match="form"):
        build_model(scene, form="fast")


def test_modal_form_is_cheaper_where_it_is_chosen():
    """The point of the modal form: fewer instructions in the ode (em-cantilever NL4, 1 and 3 modes, where the
    quadrature form had 3,920 and 12,533 before it), and far fewer for LIN0 and LIN."""
    base = load_scene("em-cantilever")
    for level, N in (("NL4", 1), ("NL4", 3), ("LIN", 3), ("LIN0", 3)):
        scene = base.with_model(modes=N, **LEVELS[level])
        modal, quad = (build_model(scene, form=f).ode.n_instructions() for f in ("modal", "quadrature"))
        assert modal < quad / 2, (level, N, modal, quad)
    assert build_model(base.with_model(modes=1)).ode.n_instructions() <= 500


def test_polynomial_algebra():
    """Products, derivatives, time derivatives and integrals of Polynomials against direct evaluation."""
    rng = np.random.default_rng(5)
    z = rng.normal(size=3)                     # [q1, q1_dot, theta_dot] for one mode
    nodes = rng.normal(size=4)
    a = Polynomial.variable(3, 0, nodes) * Polynomial.variable(3, 0) + Polynomial.variable(3, 2, 2.0)
    b = Polynomial.variable(3, 0) * Polynomial.variable(3, 0) * Polynomial.variable(3, 0) - 1.5
    np.testing.assert_allclose(value(a * b, z), value(a, z) * value(b, z), rtol=1e-14)
    np.testing.assert_allclose(value((a * b).derivative(0), z),
                               (2 * nodes * z[0]) * value(b, z) + value(a, z) * 3 * z[0] ** 2, rtol=1e-13)
    np.testing.assert_allclose(value(b.rate(1), z), 3 * z[0] ** 2 * z[1], rtol=1e-14)
    w = rng.uniform(size=4)
    np.testing.assert_allclose(value(a.inner(a, w), z), w @ value(a, z) ** 2, rtol=1e-14)
    np.testing.assert_allclose(value(a.integral(w), z), w @ value(a, z), rtol=1e-14)
    assert len(b - b) == 0


@pytest.mark.parametrize("level,N", [(level, N) for level in LEVELS for N in (1, 3)])
def test_forms_agree_on_another_scenes_modes(level, N):
    """On another scene's modes (a Ritz basis, the payload and root spring then parameters of p) both forms are
    still the same Lagrangian: a payload mass, rotary inertia and root spring unlike the basis's."""
    basis = every_term_scene(N, level)
    scene = (basis.replace("payload.mass", 1.7 * basis.payload.mass)
             .replace("payload.inertia", 0.4 * basis.payload.inertia).replace("root.K_e", 9.0))
    check_forms_agree(scene, basis=basis)


@pytest.mark.parametrize("level", [*LEVELS, "NLX"])
def test_a_model_on_its_own_modes_is_the_exact_model(level):
    """With the scene itself as basis, the parametric end conditions take the scene's values: the exact model
    to round-off (1e-12 as above), in every form of the level."""
    scene = every_term_scene(2, level) if level != "NLX" else every_term_scene(2).with_model(shortening="exact")
    for form in ("modal", "quadrature") if level != "NLX" else ("quadrature",):
        check_models_agree(build_model(scene, form=form, basis=scene), build_model(scene, form=form))


def test_scenes_on_one_basis_share_one_function():
    """The point of a basis: scenes differing in payload or root K_e share one Function (each is a structure of
    its own on its own modes); a basis of another structure is refused, naming the field."""
    basis = load_scene("em-Ke0.2")
    heavy, stiff = basis.replace("payload.mass", 0.05), basis.replace("root.K_e", 0.25)
    assert build_model(heavy, basis=basis).ode is build_model(stiff, basis=basis).ode
    assert build_model(heavy).ode is not build_model(stiff).ode
    for other in (basis.replace("arm.length", 1.2), load_scene("em-cantilever"), basis.with_model(modes=2)):
        with pytest.raises(SceneError, match="^basis"):
            build_model(heavy, basis=other)


@pytest.mark.parametrize("field,value", [("payload.mass", 0.1), ("root.K_e", 0.26), ("root.K_e", 0.14)])
def test_ritz_frequencies_on_another_basis_bound_and_converge_to_the_exact(field, value):
    """Physics of the Ritz basis, against the characteristic equation of the exact modes (model.modes): the
    hub-locked frequencies of em-Ke0.2's modes used for a scene of another payload or root spring are upper
    bounds of the exact ones (Rayleigh-Ritz), and the first one's error shrinks with the modes, to <= 1e-3
    relative at 3 (measured 2.0e-6 / 4.7e-4 / 8.9e-4 at 3 modes: the error the robust samples of such a band
    carry, against the 1.25 % frequency steps between them; the spring's natural root condition is what the
    basis represents worst)."""
    from model.modal import hub_locked_omega
    from model.modes import frequency_parameters
    errors = []
    for N in (2, 3, 4):
        basis = load_scene("em-Ke0.2").with_model(modes=N)
        scene = basis.replace(field, value)
        M0, K0 = (np.array(a)[1:, 1:] for a in build_model(scene, basis=basis).linearization(
            build_model(scene, basis=basis).p))
        ritz = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(M0, K0)).real))
        arm = scene.arm
        exact = hub_locked_omega(frequency_parameters(N, scene.root.K_e, scene.payload.mass / arm.mass),
                                 arm.EI, arm.rho, arm.length)
        assert np.all(ritz >= exact * (1 - 1e-10)), (N, ritz, exact)
        errors.append(ritz[0] / exact[0] - 1)
    assert errors[0] > errors[1] > errors[2] and errors[1] <= 1e-3, errors


def test_robust_samples_on_the_nominal_modes_keep_their_drive_frequency():
    """What the robust samples of a payload or root band carry (``ocp.slew_setup.sample_models``): at the corners
    of em-Ke0.2's three-field band (EI +-20 %, payload 0..0.1 kg, K_e +-30 %; 3 modes), the first drive-connected
    frequency (free hub, motor) on the nominal's modes is within 1e-3 of the same scene's on its own modes
    (measured <= 7.8e-4, at K_e x 1.3 with 0.1 kg)."""
    import itertools
    from model.analysis import drive_modes
    nominal = load_scene("em-Ke0.2")
    for ei, mass, ke in itertools.product((0.8, 1.2), (0.0, 0.1), (0.7, 1.3)):
        scene = (nominal.replace("arm.EI", ei * nominal.arm.EI).replace("payload.mass", mass)
                 .replace("root.K_e", ke * nominal.root.K_e))
        on_nominal, own = (drive_modes(build_model(scene, basis=b)).natural_frequency_hz[0] for b in (nominal, None))
        assert abs(on_nominal / own - 1) <= 1e-3, (ei, mass, ke, on_nominal, own)
