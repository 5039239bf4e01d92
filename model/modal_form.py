"""Polynomial modal form of the arm's mechanics for the polynomial levels LIN0, LIN and NL4 (spec §4, §6, §7).

With v = l Σ φ_i q_i and the quartic shortening u = l ∫_0^ζ (½ v_s² + ⅛ v_s⁴), the kinetic energy of the arm and
the tip mass and the potential energy are finite polynomials in q, q_dot and theta_dot: the papers' β/γ form of
§7 generalised to N modes (payload, root spring and attachment angle included). Their coefficients are the modal
integrals (mass, gyroscopic, centrifugal, shortening G2/G4 and curvature tensors, collapsed onto distinct
monomials, so each symmetric tensor entry appears once). They are computed once per mode set with numpy, on the
quadrature tables of ``model.modes`` (the same Gauss rule and spectral integration matrix C as the quadrature
form of ``model.lagrangian``): both forms are then the same Lagrangian to round-off, NL4 with its FULL energy
(spec A12, §7.4: no truncation; degree 8 in q). The payload's rotary inertia term of NL4 is not polynomial
(psi_t = asin(φ'(1)·q)) and is kept exact; hub inertia and EI stay symbols (runtime parameters).

The equations of motion are then built in CasADi SX from explicit polynomials: M(q) entry by entry (∂²T/∂ẋ²),
the velocity terms h = (∂(M ẋ)/∂q) q̇ - ∂T/∂q (expanded, or by AD of M's polynomials for more modes), and ∂U/∂q. The number of monomials
grows like C(N+8, 8) for NL4, so for many modes the quadrature form is cheaper: ``preferred_form`` chooses per
structure (measured by scripts/bench_model_cost.py, docs/bench_model_cost.json).

Variables of the polynomials: z = [q_1..q_N, q_1_dot..q_N_dot, theta_dot] (dimensionless, 1/s, rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .lagrangian import EndConditions, Mechanics, max_slope_sq
from .modes import QuadratureTables
from .scene import Scene

POLYNOMIAL_LEVELS = ("LIN0", "LIN", "NL4")
MODAL_MAX_MODES = {"LIN0": 8, "LIN": 8, "NL4": 4}
"""Largest number of modes for which the modal form's ode has fewer instructions than the quadrature form's
(em-cantilever, every level; scripts/bench_model_cost.py): above it ``preferred_form`` picks the quadrature."""


EXPLICIT_VELOCITY_TERMS_MAX_MODES = 2
"""Up to this many modes the velocity terms h are expanded into explicit polynomials (fewer instructions in the ode
and its Jacobian); above it they are the AD of M's polynomials, h = (d(M xd)/dq) q_dot - dT/dq (fewer: the
expanded h has ~2.5x the terms of T, and AD reuses M's)."""


def preferred_form(level: str, n_modes: int) -> str:
    """"modal" or "quadrature": the cheaper exact form of a level with n_modes modes (``MODAL_MAX_MODES``)."""
    return "modal" if level in POLYNOMIAL_LEVELS and n_modes <= MODAL_MAX_MODES[level] else "quadrature"


# ----------------------------------------------------------------------------- polynomials with constant coefficients

@dataclass(frozen=True, eq=False)
class Polynomial:
    """Σ_t c_t Π_v z_v^e_tv. exponents: (n_terms, n_vars) int; coefficients: (n_terms,) for a scalar or
    (n_terms, n_nodes) for a field along the arm (one value per quadrature node). Terms are distinct and
    non-zero (every operation merges equal monomials)."""

    exponents: np.ndarray
    coefficients: np.ndarray

    @classmethod
    def of(cls, exponents, coefficients) -> "Polynomial":
        """Merge equal monomials and drop zero terms."""
        e, c = np.asarray(exponents, dtype=np.int64), np.asarray(coefficients, dtype=float)
        if len(e) == 0:
            return cls(e, c)
        unique, index = np.unique(e, axis=0, return_inverse=True)
        merged = np.zeros((len(unique),) + c.shape[1:])
        np.add.at(merged, index.ravel(), c)
        keep = np.abs(merged.reshape(len(unique), -1)).max(axis=1) > 0
        return cls(unique[keep], merged[keep])

    @classmethod
    def variable(cls, n_vars: int, v: int, coefficient=1.0) -> "Polynomial":
        """coefficient * z_v (coefficient a scalar or a node array)."""
        e = np.zeros((1, n_vars), dtype=np.int64)
        e[0, v] = 1
        return cls.of(e, np.asarray(coefficient, dtype=float)[None])

    @classmethod
    def constant(cls, n_vars: int, value) -> "Polynomial":
        return cls.of(np.zeros((1, n_vars), dtype=np.int64), np.asarray(value, dtype=float)[None])

    @property
    def n_vars(self) -> int:
        return self.exponents.shape[1]

    def __len__(self) -> int:
        return len(self.exponents)

    def _coefficients_as(self, other: "Polynomial") -> np.ndarray:
        c = self.coefficients
        return np.broadcast_to(c[:, None], c.shape + other.coefficients.shape[1:]) \
            if c.ndim < other.coefficients.ndim else c

    def __add__(self, other) -> "Polynomial":
        if not isinstance(other, Polynomial):
            other = Polynomial.constant(self.n_vars, other)
        a, b = self._coefficients_as(other), other._coefficients_as(self)
        return Polynomial.of(np.vstack([self.exponents, other.exponents]), np.concatenate([a, b]))

    __radd__ = __add__

    def __neg__(self) -> "Polynomial":
        return Polynomial(self.exponents, -self.coefficients)

    def __sub__(self, other) -> "Polynomial":
        return self + (-other)

    def __rsub__(self, other) -> "Polynomial":
        return (-self) + other

    def __mul__(self, other) -> "Polynomial":
        if not isinstance(other, Polynomial):        # a constant, or node values (n_nodes,)
            other = np.asarray(other, dtype=float)
            c = self.coefficients
            c = c * other if (other.ndim == 0 or c.ndim == 2) else c[:, None] * other
            return Polynomial.of(self.exponents, c)
        e = (self.exponents[:, None, :] + other.exponents[None, :, :]).reshape(-1, self.n_vars)
        a, b = self.coefficients, other.coefficients
        if a.ndim == b.ndim == 1:
            return Polynomial.of(e, np.outer(a, b).ravel())
        a, b = (x if x.ndim == 2 else x[:, None] for x in (a, b))
        n_nodes = max(a.shape[1], b.shape[1])
        return Polynomial.of(e, (a[:, None, :] * b[None, :, :]).reshape(len(e), n_nodes))

    __rmul__ = __mul__

    def inner(self, other: "Polynomial", weights: np.ndarray) -> "Polynomial":
        """Σ_k weights_k self(ζ_k) other(ζ_k) of two fields: a scalar polynomial (a quadrature of the product)."""
        e = (self.exponents[:, None, :] + other.exponents[None, :, :]).reshape(-1, self.n_vars)
        return Polynomial.of(e, ((self.coefficients * weights) @ other.coefficients.T).ravel())

    def integral(self, weights: np.ndarray) -> "Polynomial":
        """Σ_k weights_k self(ζ_k): a scalar polynomial."""
        return Polynomial.of(self.exponents, self.coefficients @ weights)

    def mapped(self, matrix: np.ndarray) -> "Polynomial":
        """The field (matrix @ node values), e.g. the cumulative integral with the integration matrix C."""
        return Polynomial.of(self.exponents, self.coefficients @ np.asarray(matrix).T)

    def derivative(self, v: int) -> "Polynomial":
        """∂/∂z_v."""
        k = self.exponents[:, v] > 0
        e = self.exponents[k].copy()
        power = e[:, v].astype(float)
        e[:, v] -= 1
        c = self.coefficients[k]
        return Polynomial.of(e, c * (power if c.ndim == 1 else power[:, None]))

    def rate(self, n_modes: int) -> "Polynomial":
        """d/dt of a polynomial in q: Σ_i ∂/∂q_i * q_i_dot (variables z = [q, q_dot, ...])."""
        out = Polynomial.of(np.zeros((0, self.n_vars), dtype=np.int64),
                            np.zeros((0,) + self.coefficients.shape[1:]))
        for i in range(n_modes):
            out = out + self.derivative(i) * Polynomial.variable(self.n_vars, n_modes + i)
        return out


class Evaluator:
    """CasADi SX values of scalar Polynomials in the symbols z (n_vars,), sharing one monomial per exponent
    (each monomial costs one multiplication: a smaller monomial times one variable)."""

    def __init__(self, z: ca.SX):
        self.z = z
        self._monomials = {(0,) * z.shape[0]: ca.SX(1)}

    def monomial(self, exponent) -> ca.SX:
        key = tuple(int(x) for x in exponent)
        if key not in self._monomials:
            v = max(i for i, x in enumerate(key) if x > 0)
            lower = list(key)
            lower[v] -= 1
            self._monomials[key] = self.monomial(lower) * self.z[v]
        return self._monomials[key]

    def __call__(self, p: Polynomial) -> ca.SX:
        return sum((float(c) * self.monomial(e) for e, c in zip(p.exponents, p.coefficients)), ca.SX(0))


# ----------------------------------------------------------------------------- energies as polynomials

@dataclass(frozen=True, eq=False)
class ModalEnergies:
    """The energies of one mode set and scene structure as sums of Polynomials in z = [q, q_dot, theta_dot], each
    term (polynomial, coefficient): kinetic [J] of the arm and the tip mass (and, for LIN, of the payload's
    linearised rotation), without the hub; potential U/EI [1/m] (curvature and root spring; U = EI * potential);
    tip_shortening u(l) [m]. With numeric end conditions each sum is one term of coefficient 1; with parametric ones
    the payload's and the root spring's terms carry their SX parameter."""

    n_modes: int
    kinetic: tuple[tuple[Polynomial, float | ca.SX], ...]
    potential: tuple[tuple[Polynomial, float | ca.SX], ...]
    tip_shortening: Polynomial


def _merged(terms: list) -> tuple[tuple[Polynomial, float | ca.SX], ...]:
    """The terms (polynomial, coefficient) with every numeric one folded into the first (of coefficient 1)."""
    first, rest = terms[0][0], []
    for poly, c in terms[1:]:
        if isinstance(c, ca.SX):
            rest.append((poly, c))
        else:
            first = first + poly * c
    return ((first, 1.0), *rest)


def modal_energies(scene: Scene, tab: QuadratureTables, level: str,
                   ends: EndConditions | None = None) -> ModalEnergies:
    """The polynomial energies of level "LIN" or "NL4" (LIN0 uses LIN's) on the quadrature tables ``tab``:
    the same sums as ``model.lagrangian.energies``, expanded once into monomials (spec §6.2); ``ends`` (default:
    the scene's own) the payload and root spring."""
    arm, hub = scene.arm, scene.hub
    ends = ends or EndConditions.of_scene(scene)
    l, rho, R = arm.length, arm.rho, hub.radius
    se, ce = np.sin(scene.root.eta), np.cos(scene.root.eta)
    N = tab.phi.shape[1]
    n_vars = 2 * N + 1
    zero_field = Polynomial.of(np.zeros((0, n_vars), dtype=np.int64), np.zeros((0, len(tab.w))))

    def field(values: np.ndarray) -> Polynomial:       # Σ_i values[:, i] q_i
        return sum((Polynomial.variable(n_vars, i, values[:, i]) for i in range(N)), zero_field)

    def scalar(values: np.ndarray) -> Polynomial:      # Σ_i values[i] q_i
        return sum((Polynomial.variable(n_vars, i, values[i]) for i in range(N)),
                   Polynomial.constant(n_vars, 0.0))

    thd = Polynomial.variable(n_vars, 2 * N)
    v, vs = field(l * tab.phi), field(tab.dphi)
    v_t = scalar(l * tab.phi_tip)
    if level == "LIN":
        u = ud = zero_field
        u_t = ud_t = Polynomial.constant(n_vars, 0.0)
    else:
        vs2 = vs * vs
        f = vs2 * 0.5 + vs2 * vs2 * 0.125             # quartic shortening series (spec §2.2)
        fd = f.rate(N)
        u, ud = f.mapped(l * tab.C), fd.mapped(l * tab.C)
        u_t, ud_t = f.integral(l * tab.w), fd.integral(l * tab.w)

    def velocity(vv, vvd, ss, uu, uud):                # arm-frame components (spec K1)
        return thd * (R * se) - uud - thd * vv, thd * (R * ce) + vvd + thd * ss - thd * uu

    Vx, Vy = velocity(v, v.rate(N), l * tab.zeta, u, ud)
    w = rho * l * tab.w
    kinetic = [((Vx.inner(Vx, w) + Vy.inner(Vy, w)) * 0.5, 1.0)]
    if ends.has_mass:
        Vx_t, Vy_t = velocity(v_t, v_t.rate(N), l, u_t, ud_t)
        kinetic.append((Vx_t * Vx_t + Vy_t * Vy_t, 0.5 * ends.mass))
    if ends.has_inertia and level == "LIN":            # psi_t ≈ v_s(l): polynomial (NL4's exact one is not)
        omega = thd + scalar(tab.dphi_tip).rate(N)
        kinetic.append((omega * omega, 0.5 * ends.inertia))

    vss = field(tab.ddphi)
    curvature = vss * vss if level == "LIN" else vss * vss * (vs * vs + 1.0)
    potential = [(curvature.integral(tab.w / (2 * l)), 1.0)]
    if not ends.clamped:
        slope_0 = scalar(tab.dphi_root)
        potential.append((slope_0 * slope_0, 0.5 * ends.K_e / l))
    return ModalEnergies(N, _merged(kinetic), _merged(potential), u_t)


def _terms(terms, evaluate) -> ca.SX:
    """Σ coefficient x evaluate(polynomial) over the terms (the first's coefficient is 1)."""
    out = evaluate(terms[0][0])
    for poly, c in terms[1:]:
        out = out + c * evaluate(poly)
    return out


# ----------------------------------------------------------------------------- equations of motion in SX

def modal_mechanics(scene: Scene, tab: QuadratureTables, level: str, q, qd, thd, EI, I_H,
                    ends: EndConditions | None = None) -> Mechanics:
    """Mechanics of level "LIN" or "NL4" from the polynomial energies (arguments as
    ``model.lagrangian.quadrature_mechanics``): M and h explicit polynomials (h by their AD above
    EXPLICIT_VELOCITY_TERMS_MAX_MODES), plus the hub inertia and NL4's exact payload rotation."""
    ends = ends or EndConditions.of_scene(scene)
    en = modal_energies(scene, tab, level, ends)
    N = en.n_modes
    z = ca.vertcat(q, qd, thd)
    ev = Evaluator(z)
    rates = [2 * N] + list(range(N, 2 * N))           # theta_dot, then q_dot: the order of xd
    xd = ca.vertcat(thd, qd)
    M = ca.SX(N + 1, N + 1)
    for i in range(N + 1):
        for j in range(i + 1):
            M[i, j] = M[j, i] = _terms(en.kinetic, lambda T: ev(T.derivative(rates[i]).derivative(rates[j])))
    if N <= EXPLICIT_VELOCITY_TERMS_MAX_MODES:
        h = _terms(en.kinetic, lambda T: ca.vertcat(*[_grouped(ev, _velocity_terms(T, N, r), N)
                                                      for r in range(N + 1)]))
    else:
        h = ca.jtimes(ca.mtimes(M, xd), q, qd) - ca.vertcat(0, ca.gradient(0.5 * ca.dot(xd, ca.mtimes(M, xd)), q))
    M[0, 0] += I_H
    if ends.has_inertia and level == "NL4":           # ½ J_M omega², omega = theta_dot + d/dt asin(φ'(1)·q)
        slope = ca.dot(ca.DM(tab.dphi_tip), q)
        a = ca.vertcat(1, ca.DM(tab.dphi_tip) / ca.sqrt(1 - slope**2))   # d omega / d xd
        M += ends.inertia * ca.mtimes(a, a.T)
        h += ends.inertia * a * ca.jtimes(ca.dot(a, xd), q, qd)          # Kane's form (omega is integrable)
    T = 0.5 * ca.dot(xd, ca.mtimes(M, xd))
    U = EI * _terms(en.potential, ev)
    grad_U = EI * ca.vertcat(*[_terms(en.potential, lambda V: ev(V.derivative(i))) for i in range(N)])
    l = scene.arm.length
    return Mechanics(T=T, U=U, M=M, h=h, grad_U=grad_U, tip_deflection=l * ca.dot(ca.DM(tab.phi_tip), q),
                     tip_shortening=ev(en.tip_shortening), max_slope_sq=max_slope_sq(tab, q))


def _velocity_terms(T: Polynomial, N: int, row: int) -> Polynomial:
    """h of row (0: theta, 1..N: q) as a polynomial: d/dt (dT/dxd_row) at xdd = 0, minus dT/dx_row."""
    rate = 2 * N if row == 0 else N + row - 1
    h = T.derivative(rate).rate(N)
    return h if row == 0 else h - T.derivative(row - 1)


def _grouped(ev: Evaluator, p: Polynomial, N: int) -> ca.SX:
    """p evaluated as Σ over its velocity monomials of (a polynomial in q) x (that velocity monomial)."""
    vel = p.exponents[:, N:]
    keys, index = np.unique(vel, axis=0, return_inverse=True)
    out = ca.SX(0)
    for k, key in enumerate(keys):
        sel = index.ravel() == k
        e = p.exponents[sel].copy()
        e[:, N:] = 0
        out += ev(Polynomial(e, p.coefficients[sel])) * ev.monomial(np.r_[np.zeros(N, int), key])
    return out
