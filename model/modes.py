"""Hub-locked assumed modes of the arm (spec §5) and the quadrature tables of §6.1.

Everything here is dimensionless: span coordinate ζ = s/l ∈ [0, 1], frequency parameter P with
P⁴ = ω² ρ l⁴ / EI, root stiffness K_e = K_t l / EI (math.inf: clamped root), payload ratios
a2 = M/m_A and a3 = J_M/(m_A l²). Derivatives are d/dζ. Pure numpy/scipy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import legendre
from scipy.optimize import brentq

from .errors import SceneError

N_MAX = 8              # most modes offered
_SCAN_START = 1e-6     # root scan start (spec §5.3)
_SCAN_STEP = 0.02      # root scan step, <= 0.05 (spec §5.3)
_NORM_ORDER = 128      # Gauss points of the payload inner product (exact to round-off up to P ~ 40)


# ----------------------------------------------------------------------------- validation

def _integer(name: str, value, lo: int, hi: float = math.inf) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise SceneError(name, value, f"must be an integer in {lo}..{hi}" if hi < math.inf
                         else f"must be an integer >= {lo}")
    return int(value)


def _real(name: str, value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise SceneError(name, value, "must be a real number") from None


def _checked(n, K_e, a2, a3) -> tuple[int, float, float, float]:
    n, K_e, a2, a3 = _integer("n", n, 1, N_MAX), _real("K_e", K_e), _real("a2", a2), _real("a3", a3)
    if not K_e > 0:  # also rejects NaN
        raise SceneError("K_e", K_e, "root stiffness must be > 0 (math.inf for a clamped root)")
    for name, value in (("a2", a2), ("a3", a3)):
        if not (math.isfinite(value) and value >= 0):
            raise SceneError(name, value, "payload ratio must be finite and >= 0")
    return n, K_e, a2, a3


# ----------------------------------------------------------------------------- frequencies

def _spring_weights(K_e: float) -> tuple[float, float]:
    """(K_e, 1)/(1 + K_e) without inf/inf: the weights of Δ_c and P Δ_p."""
    return (1.0, 0.0) if math.isinf(K_e) else (K_e / (1.0 + K_e), 1.0 / (1.0 + K_e))


def _characteristic(P, K_e: float, a2: float, a3: float):
    """[K_e Δ_c + P Δ_p] / ((1 + K_e) cosh P), spec §5.2-5.3, further divided by the positive
    (w + (1-w) P)(1 + a2 P)(1 + a3 P³), w = K_e/(1+K_e), so that |F| = O(1) for every P >= 0."""
    w, wc = _spring_weights(K_e)
    s, c, t = np.sin(P), np.cos(P), np.tanh(P)
    e = np.exp(-P)
    sech = 2 * e / (1 + e * e)
    m = c * t - s  # (c sh - s ch)/ch
    p = c * t + s  # (c sh + s ch)/ch
    d_c = sech + c + a2 * P * m - a3 * P**3 * p + a2 * a3 * P**4 * (sech - c)
    d_p = m - 2 * a2 * P * s * t - 2 * a3 * P**3 * c - a2 * a3 * P**4 * m
    return (w * d_c + wc * P * d_p) / ((w + wc * P) * (1 + a2 * P) * (1 + a3 * P**3))


def frequency_parameters(n: int, K_e: float, a2: float = 0.0, a3: float = 0.0) -> np.ndarray:
    """First n roots P_i (dimensionless, shape (n,), increasing) of the characteristic equation of
    spec §5.2: K_e Δ_c + P Δ_p = 0 for finite K_e > 0, Δ_c = 0 for K_e = math.inf.

    n in 1..8; K_e = K_t l/EI > 0 or math.inf; a2 = M/m_A >= 0; a3 = J_M/(m_A l²) >= 0.
    The hub-locked natural frequencies are ω_i = P_i² sqrt(EI/(ρ l⁴)) [rad/s].
    """
    n, K_e, a2, a3 = _checked(n, K_e, a2, a3)
    # Extra tip mass/inertia lowers every P_i and the clamped root raises them, so P_n < nπ
    # (clamped-free, no payload: P_n ≈ (n - 1/2)π); scanning to (n + 1)π cannot miss a root.
    grid = np.arange(_SCAN_START, (n + 1) * math.pi, _SCAN_STEP)
    values = _characteristic(grid, K_e, a2, a3)
    brackets = np.flatnonzero((values[:-1] != 0) & (values[:-1] * values[1:] <= 0))[:n]
    if len(brackets) < n:
        raise RuntimeError(f"found {len(brackets)} of {n} roots (K_e={K_e}, a2={a2}, a3={a3})")
    roots = np.array([brentq(_characteristic, grid[i], grid[i + 1], args=(K_e, a2, a3),
                             xtol=1e-14, rtol=4 * np.finfo(float).eps) for i in brackets])
    residual = np.abs(_characteristic(roots, K_e, a2, a3))
    if residual.max() > 1e-9:  # F is continuous, so a bracket always holds a root: only a bug gets here
        raise RuntimeError(f"characteristic function {residual.max():.1e} at an accepted root")
    return roots


# ----------------------------------------------------------------------------- mode shapes

def _basis(P, zeta, k: int) -> np.ndarray:
    """Stable basis of §5.4 (sin Pζ, cos Pζ, e^{-Pζ}, e^{-P(1-ζ)}) differentiated k times and
    divided by P^k. P and zeta broadcast against each other; a last axis of length 4 is added."""
    x = P * zeta
    s, c = np.sin(x), np.cos(x)
    trig = ((s, c), (c, -s), (-s, -c), (-c, s))[k % 4]
    return np.stack([*trig, (-1) ** k * np.exp(-x), np.exp(x - P)], axis=-1)


def _bc_matrix(P: float, K_e: float, a2: float, a3: float) -> np.ndarray:
    """4×4 matrix of (B1)-(B4) in the stable basis; row of derivative order k scaled by P^{-k},
    (B2) by 1/(1+K_e), (B3) by 1/(1 + a3 P³), (B4) by 1/(1 + a2 P). Rows are O(1)."""
    b = lambda z, k: _basis(P, z, k)
    root = b(0.0, 1) if math.isinf(K_e) else (b(0.0, 2) - K_e / P * b(0.0, 1)) / (1 + K_e)
    return np.array([b(0.0, 0),
                     root,
                     (b(1.0, 2) - a3 * P**3 * b(1.0, 1)) / (1 + a3 * P**3),
                     (b(1.0, 3) + a2 * P * b(1.0, 0)) / (1 + a2 * P)])


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ModeSet:
    """N hub-locked modes φ_i(ζ) = c_i1 sin P_iζ + c_i2 cos P_iζ + c_i3 e^{-P_iζ} + c_i4 e^{-P_i(1-ζ)}.

    P: (N,) frequency parameters [-]; coeffs: (N, 4) coefficients in that basis; K_e, a2, a3 as in
    frequency_parameters. Arrays are read-only.
    """
    P: np.ndarray
    coeffs: np.ndarray
    K_e: float
    a2: float
    a3: float

    def __post_init__(self):
        object.__setattr__(self, "P", _frozen(self.P))
        object.__setattr__(self, "coeffs", _frozen(self.coeffs))

    @property
    def n(self) -> int:
        """Number of modes N."""
        return len(self.P)

    def shape(self, zeta, k: int = 0) -> np.ndarray:
        """k-th derivative d^kφ_i/dζ^k (k = 0..4, dimensionless) at the points zeta (1-D array-like
        in [0, 1], or a scalar): shape (len(zeta), N)."""
        k = _integer("k", k, 0, 4)
        zeta = np.atleast_1d(np.asarray(zeta, dtype=float))
        if zeta.ndim != 1:
            raise SceneError("zeta", zeta.shape, "must be a scalar or a 1-D array")
        basis = _basis(self.P, zeta[:, None], k)  # (len(zeta), N, 4)
        return self.P**k * np.einsum("zni,ni->zn", basis, self.coeffs)


def mode_set(n: int, K_e: float, a2: float = 0.0, a3: float = 0.0) -> ModeSet:
    """First n hub-locked modes (spec §5), arguments as in frequency_parameters.

    Coefficients: null vector of the scaled 4×4 (B1)-(B4) matrix (right singular vector of the
    smallest singular value). Normalised per §5.5: ⟨φi,φj⟩ = ∫φiφj dζ + a2 φi(1)φj(1) +
    a3 φi'(1)φj'(1) = δij, with φi(1) > 0 (φi'(1) > 0 if |φi(1)| < 1e-12).
    """
    P = frequency_parameters(n, K_e, a2, a3)
    K_e, a2, a3 = float(K_e), float(a2), float(a3)
    null = [np.linalg.svd(_bc_matrix(p, K_e, a2, a3))[2][-1] for p in P]
    raw = ModeSet(P, null, K_e, a2, a3)
    z, w = _gauss(_NORM_ORDER)
    tip, dtip = raw.shape(1.0)[0], raw.shape(1.0, 1)[0]
    norm = np.sqrt(w @ raw.shape(z) ** 2 + a2 * tip**2 + a3 * dtip**2)
    sign = np.where(np.abs(tip) < 1e-12 * norm, np.sign(dtip), np.sign(tip))
    return ModeSet(P, raw.coeffs * (sign / norm)[:, None], K_e, a2, a3)


# ----------------------------------------------------------------------------- quadrature

@lru_cache(maxsize=None)
def _gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = legendre.leggauss(n)
    return _frozen((x + 1) / 2), _frozen(w / 2)


def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """n-point Gauss-Legendre rule on [0, 1]: nodes (n,) increasing and weights (n,) summing to 1.
    Exact for polynomials of degree <= 2n - 1."""
    z, w = _gauss(_integer("n", n, 1))
    return z.copy(), w.copy()


def integration_matrix(nodes: np.ndarray) -> np.ndarray:
    """Spectral integration matrix C (n, n) of spec §6.1: C[k, j] = ∫_0^{nodes[k]} ℓ_j(χ) dχ, with ℓ_j
    the Lagrange basis on the n distinct `nodes` (1-D, in [0, 1]); so (C f)_k ≈ ∫_0^{nodes[k]} f.
    Built as C = V_int V⁻¹ with Legendre polynomials on [0, 1] (stable, unlike monomials)."""
    nodes = np.asarray(nodes, dtype=float)
    if nodes.ndim != 1 or len(nodes) == 0 or len(np.unique(nodes)) != len(nodes):
        raise SceneError("nodes", nodes, "must be a non-empty 1-D array of distinct points")
    x, n = 2 * nodes - 1, len(nodes)
    V = legendre.legvander(x, n)  # P_0 .. P_n at x
    V_int = np.empty((n, n))      # ∫_{-1}^{x} P_m: x + 1 for m = 0, (P_{m+1} - P_{m-1})/(2m+1) else
    V_int[:, 0] = x + 1
    V_int[:, 1:] = (V[:, 2:] - V[:, :-2]) / (2 * np.arange(1, n) + 1)
    return 0.5 * np.linalg.solve(V[:, :n].T, V_int.T).T


def default_quadrature_order(P_max: float) -> int:
    """Gauss order n_g = max(16, ceil(2 P_max) + 8) of spec §6.1 for highest frequency parameter P_max."""
    return max(16, math.ceil(2 * P_max) + 8)


@dataclass(frozen=True, eq=False)
class QuadratureTables:
    """Constant tables for the quadrature Lagrangian (spec §6.1); all dimensionless.

    zeta, w: (n_g,) Gauss nodes/weights on [0, 1]; phi, dphi, ddphi: (n_g, N) φ_i, φ_i', φ_i'' at
    the nodes; C: (n_g, n_g) integration matrix on the nodes; phi_tip, dphi_tip, dphi_root,
    ddphi_root: (N,) φ_i(1), φ_i'(1), φ_i'(0), φ_i''(0).
    """
    zeta: np.ndarray
    w: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    ddphi: np.ndarray
    C: np.ndarray
    phi_tip: np.ndarray
    dphi_tip: np.ndarray
    dphi_root: np.ndarray
    ddphi_root: np.ndarray

    def __post_init__(self):
        for name in self.__dataclass_fields__:
            object.__setattr__(self, name, _frozen(getattr(self, name)))


def quadrature_tables(modes: ModeSet, n_g: int | None = None) -> QuadratureTables:
    """Tables of `modes` on an n_g-point Gauss rule; n_g defaults to default_quadrature_order(P_N)."""
    n_g = default_quadrature_order(modes.P[-1]) if n_g is None else _integer("n_g", n_g, 1)
    zeta, w = _gauss(n_g)
    dphi_ends = modes.shape([0.0, 1.0], 1)
    return QuadratureTables(zeta=zeta, w=w, phi=modes.shape(zeta), dphi=modes.shape(zeta, 1),
                            ddphi=modes.shape(zeta, 2), C=integration_matrix(zeta),
                            phi_tip=modes.shape(1.0)[0], dphi_tip=dphi_ends[1],
                            dphi_root=dphi_ends[0], ddphi_root=modes.shape(0.0, 2)[0])
