"""Hub-locked assumed modes (spec §5) and quadrature tools (§6.1), checked against published values,
exact identities of the eigenproblem and references computed independently here."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from model.modes import (ModeSet, default_quadrature_order, frequency_parameters, gauss_legendre,
                         integration_matrix, mode_set, quadrature_tables)

INF = math.inf
CLAMPED_FREE = [1.875104068711961, 4.694091132974175, 7.854757438237613, 10.99554073487547,
                14.13716839104647]
PINNED_FREE = [3.926602312047919, 7.068582745628732]  # roots of tan P = tanh P
STIFFNESSES = [1e-3, 0.2, 100.0, 1e8, INF]
PAYLOADS = [(0.0, 0.0), (0.5, 0.1), (10.0, 1.0)]
CASES = [(K_e, a2, a3) for K_e in STIFFNESSES for a2, a3 in PAYLOADS]

# independent reference quadrature: 200-point Gauss on [0, 1]
_x, _w = np.polynomial.legendre.leggauss(200)
Z_REF, W_REF = (_x + 1) / 2, _w / 2


@pytest.fixture(scope="module", params=CASES, ids=lambda c: "K_e=%g,a2=%g,a3=%g" % c)
def modes(request) -> ModeSet:
    return mode_set(8, *request.param)


# ----------------------------------------------------------------------------- frequencies

def test_clamped_free_roots():
    P = frequency_parameters(8, INF)
    np.testing.assert_allclose(P[:5], CLAMPED_FREE, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P[5:], (2 * np.arange(6, 9) - 1) * np.pi / 2, rtol=0, atol=1e-6)


def test_stiff_spring_is_clamped():
    np.testing.assert_allclose(frequency_parameters(8, 1e8), frequency_parameters(8, INF), rtol=1e-6)
    np.testing.assert_allclose(frequency_parameters(8, 1e8, 0.5, 0.1),
                               frequency_parameters(8, INF, 0.5, 0.1), rtol=1e-6)


def test_soft_spring_tends_to_pinned_free_plus_rigid_mode():
    K_e = 1e-6
    P = frequency_parameters(3, K_e)
    assert P[0] == pytest.approx((3 * K_e) ** 0.25, rel=1e-2)
    np.testing.assert_allclose(P[1:], PINNED_FREE, rtol=0, atol=1e-4)


@pytest.mark.parametrize("K_e", [0.2, 1.0, 10.0, 100.0])
def test_spring_root_tip_mass_duality(K_e):
    np.testing.assert_allclose(frequency_parameters(8, K_e), frequency_parameters(8, INF, 1 / K_e),
                               rtol=1e-10)


@pytest.mark.parametrize("a2", [0.5, 1.0, 2.0])
def test_clamped_tip_mass_first_root(a2):
    def naive(P):  # plain form, fine for P < 3
        return 1 + np.cos(P) * np.cosh(P) + a2 * P * (np.cos(P) * np.sinh(P) - np.sin(P) * np.cosh(P))
    grid = np.linspace(0.01, 3, 3000)
    i = np.flatnonzero(np.sign(naive(grid[:-1])) != np.sign(naive(grid[1:])))[0]
    reference = brentq(naive, grid[i], grid[i + 1], xtol=1e-15)
    assert frequency_parameters(1, INF, a2)[0] == pytest.approx(reference, abs=1e-12)


def test_clamped_tip_mass_blevins():
    assert frequency_parameters(1, INF, 1.0)[0] == pytest.approx(1.24791, abs=1e-5)


@pytest.mark.parametrize("K_e,a2,a3", CASES)
def test_no_root_missed_or_duplicated(K_e, a2, a3):
    """Count sign changes of the plain determinant of spec §5.2 on a fine grid (independent form)."""
    P = frequency_parameters(8, K_e, a2, a3)
    grid = np.linspace(1e-6, P[-1] + 0.5 * (P[-1] - P[-2]), 200_000)
    s, c, sh, ch = np.sin(grid), np.cos(grid), np.sinh(grid), np.cosh(grid)
    d_c = (1 + c * ch + a2 * grid * (c * sh - s * ch) - a3 * grid**3 * (s * ch + c * sh)
           + a2 * a3 * grid**4 * (1 - c * ch))
    d_p = ((c * sh - s * ch) - 2 * a2 * grid * s * sh - 2 * a3 * grid**3 * c * ch
           - a2 * a3 * grid**4 * (c * sh - s * ch))
    f = d_c if K_e == INF else K_e * d_c + grid * d_p
    changes = grid[1:][np.sign(f[:-1]) != np.sign(f[1:])]
    assert len(changes) == 8
    np.testing.assert_allclose(changes, P, rtol=0, atol=2 * (grid[1] - grid[0]))


# ----------------------------------------------------------------------------- mode shapes

def test_boundary_conditions(modes):
    P, K_e, a2, a3 = modes.P, modes.K_e, modes.a2, modes.a3
    scale = np.abs(modes.shape(Z_REF)).max(axis=0)  # max |φ_i|; each condition scaled by P^k max|φ|
    d = lambda z, k: modes.shape(z, k)[0]
    b1 = d(0, 0) / scale
    if K_e == INF:
        b2 = d(0, 1) / (P * scale)
    else:
        b2 = (d(0, 2) - K_e * d(0, 1)) / ((P**2 + K_e * P) * scale)
    b3 = (d(1, 2) - a3 * P**4 * d(1, 1)) / (P**2 * (1 + a3 * P**3) * scale)
    b4 = (d(1, 3) + a2 * P**4 * d(1, 0)) / (P**3 * (1 + a2 * P) * scale)
    assert np.abs([b1, b2, b3, b4]).max() < 1e-10
    np.testing.assert_allclose(modes.shape(Z_REF, 4), P**4 * modes.shape(Z_REF), rtol=0,
                               atol=1e-10 * (P**4 * scale).max())


def test_orthonormal_in_payload_inner_product(modes):
    phi, tip, dtip = modes.shape(Z_REF), modes.shape(1.0)[0], modes.shape(1.0, 1)[0]
    gram = phi.T @ (W_REF[:, None] * phi) + modes.a2 * np.outer(tip, tip) + modes.a3 * np.outer(dtip, dtip)
    np.testing.assert_allclose(gram, np.eye(modes.n), rtol=0, atol=1e-10)


def test_stiffness_identity(modes):
    dd = modes.shape(Z_REF, 2)
    stiffness = dd.T @ (W_REF[:, None] * dd)
    if modes.K_e != INF:
        root = modes.shape(0.0, 1)[0]
        stiffness += modes.K_e * np.outer(root, root)
    P4 = modes.P**4
    np.testing.assert_allclose(stiffness / np.sqrt(np.outer(P4, P4)), np.eye(modes.n), rtol=0, atol=1e-8)


def test_sign_convention(modes):
    assert np.all(modes.shape(1.0)[0] > 0)


@pytest.mark.parametrize("K_e,a2", [(K_e, a2) for K_e in STIFFNESSES for a2 in (0.0, 0.5, 10.0)])
def test_node_count_without_rotary_inertia(K_e, a2):
    """Mode i has i - 1 interior zeros (oscillation property of a beam with tip point mass; a tip
    rotary inertia a3 > 0 breaks it: one mode is then a tip-rotation mode without a node)."""
    modes = mode_set(8, K_e, a2)
    z = np.concatenate([np.linspace(1e-3, 0.99, 4000), 1 - np.geomspace(1e-2, 1e-12, 400), [1.0]])
    phi = modes.shape(z)  # dense near the tip, where a heavy payload pushes the last zero
    zeros = np.count_nonzero(np.sign(phi[:-1]) != np.sign(phi[1:]), axis=0)
    np.testing.assert_array_equal(zeros, np.arange(modes.n))


def test_clamped_free_tip_value_is_two():
    np.testing.assert_allclose(mode_set(8, INF).shape(1.0)[0], 2.0, rtol=0, atol=1e-10)


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_derivatives_match_finite_differences(modes, k):
    z, h = np.linspace(0.05, 0.95, 7), 1e-6
    fd = (modes.shape(z + h, k - 1) - modes.shape(z - h, k - 1)) / (2 * h)
    scale = np.abs(modes.shape(Z_REF)).max(axis=0) * modes.P**k
    np.testing.assert_allclose(modes.shape(z, k) / scale, fd / scale, rtol=0, atol=1e-6)


def test_mode_set_shapes_and_scalar_zeta():
    m = mode_set(3, 0.2, 0.5, 0.1)
    assert m.n == 3 and m.P.shape == (3,) and m.coeffs.shape == (3, 4)
    assert m.shape(0.5).shape == (1, 3) and m.shape([0.1, 0.2], 2).shape == (2, 3)
    with pytest.raises(ValueError):
        m.P[0] = 1.0  # read-only


# ----------------------------------------------------------------------------- quadrature

def test_gauss_legendre_exact_for_degree_2n_minus_1():
    z, w = gauss_legendre(10)
    assert z.shape == w.shape == (10,) and np.all((0 < z) & (z < 1))
    for d in range(20):
        assert w @ z**d == pytest.approx(1 / (d + 1), abs=1e-15)


def test_integration_matrix_polynomials_and_cosine():
    z, _ = gauss_legendre(24)
    C = integration_matrix(z)
    for d in range(24):
        np.testing.assert_allclose(C @ z**d, z ** (d + 1) / (d + 1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(C @ np.cos(5 * z), np.sin(5 * z) / 5, rtol=0, atol=1e-10)


def test_integration_matrix_on_other_nodes():
    z = (1 - np.cos(np.pi * np.arange(17) / 16)) / 2  # Chebyshev-Lobatto points, including 0 and 1
    C = integration_matrix(z)
    np.testing.assert_allclose(C @ np.exp(z), np.exp(z) - 1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(C[0], 0, atol=1e-15)


def test_default_quadrature_order():
    assert default_quadrature_order(1.875) == 16
    assert default_quadrature_order(23.56194490192345) == 56  # ceil(47.12) + 8


def test_quadrature_tables():
    m = mode_set(6, 0.2, 0.5, 0.1)
    t = quadrature_tables(m)
    n_g = default_quadrature_order(m.P[-1])
    assert t.zeta.shape == t.w.shape == (n_g,) and t.C.shape == (n_g, n_g)
    assert t.phi.shape == t.dphi.shape == t.ddphi.shape == (n_g, 6)
    np.testing.assert_array_equal(t.dphi, m.shape(t.zeta, 1))
    np.testing.assert_array_equal(t.ddphi_root, m.shape(0.0, 2)[0])
    np.testing.assert_array_equal(t.dphi_root, m.shape(0.0, 1)[0])
    np.testing.assert_array_equal(t.phi_tip, m.shape(1.0)[0])
    np.testing.assert_array_equal(t.dphi_tip, m.shape(1.0, 1)[0])
    # spec §6.1: integration matrix and nested Gauss rule agree to round-off on the shortening integrand
    f = (t.dphi @ np.full(6, 0.1)) ** 2
    nested = np.array([zk * (t.w @ (m.shape(zk * t.zeta, 1) @ np.full(6, 0.1)) ** 2) for zk in t.zeta])
    np.testing.assert_allclose(t.C @ f, nested, rtol=0, atol=1e-12)
    # the tables integrate the mass-normalised modes: ∫φ² + a2 φ(1)² + a3 φ'(1)² = 1
    np.testing.assert_allclose(t.w @ t.phi**2 + m.a2 * t.phi_tip**2 + m.a3 * t.dphi_tip**2, 1, atol=1e-12)
    assert quadrature_tables(m, 20).zeta.shape == (20,)


# ----------------------------------------------------------------------------- validation

@pytest.mark.parametrize("args,name", [
    ((0, 1.0), "n"), ((9, 1.0), "n"), ((2.0, 1.0), "n"), ((True, 1.0), "n"),
    ((2, 0.0), "K_e"), ((2, -1.0), "K_e"), ((2, math.nan), "K_e"), ((2, "stiff"), "K_e"),
    ((2, 1.0, -0.1), "a2"), ((2, 1.0, math.inf), "a2"), ((2, 1.0, 0.0, -1.0), "a3"),
    ((2, 1.0, 0.0, math.nan), "a3"),
])
@pytest.mark.parametrize("func", [frequency_parameters, mode_set])
def test_invalid_arguments(func, args, name):
    with pytest.raises(ValueError, match=rf"^{name} = "):
        func(*args)


def test_invalid_quadrature_arguments():
    m = mode_set(2, INF)
    with pytest.raises(ValueError, match="^k = "):
        m.shape(0.5, 5)
    with pytest.raises(ValueError, match="^n_g = "):
        quadrature_tables(m, 0)
    with pytest.raises(ValueError, match="^n = "):
        gauss_legendre(0)
    with pytest.raises(ValueError, match="^nodes = "):
        integration_matrix(np.array([0.1, 0.1]))
