"""Kinematics and energies of the arm as CasADi SX expressions, one evaluation for any number of modes (spec §6.2).

Everything is written once for the flexible levels LIN, NL4 and NLX; the level only picks the shortening function
``f``, the curvature and the root-spring and payload-rotation forms. Integrals over the span use the Gauss rule of
the quadrature tables; the cumulative shortening integral u(ζ_k) = l ∫_0^ζ_k f(v_s) dχ uses the spectral
integration matrix ``C`` of those tables (the cheaper variant of the nested rule in spec §6.1). This quadrature
form is the reference of every level; ``model.modal_form`` expands the polynomial levels into monomials.

Symbols (SX column vectors): ``q`` and ``qd`` (N,) modal coordinates and rates (dimensionless, 1/s),
``thd`` hub rate [rad/s]; parameters ``EI`` [N m^2] and ``I_H`` (hub + rotor inertia) [kg m^2]; the payload and the
root spring as ``EndConditions``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.polynomial import legendre

from .modes import QuadratureTables, gauss_legendre, integration_matrix
from .scene import Scene

NLX_PANEL_NODES = 10
"""Gauss nodes per panel of NLX's composite rule (``nlx_tables``)."""
NLX_PANELS_FROM = 40
"""Gauss order n_g from which NLX integrates on round(n_g / 8) panels of NLX_PANEL_NODES nodes instead of one
n_g-point rule (N >= 6 modes). The dense n_g x n_g cumulative-shortening matrix and its AD dominate NLX's cost
(the rule's C acts on f and on every mode's f'(v_s) φ_i'); on panels it is block lower-triangular with dense
p x p blocks, so the ode of 6 modes has 27k instead of 46k instructions. Against a converged 80-point rule, at
random states with max v_s^2 = 0.003 / 0.1 / 0.8, 5 x 10 panels are as exact as the 41-point rule or better
(relative ode error 8e-13 / 3e-10 / 8e-7 vs 1e-13 / 9e-11 / 2e-5, em-Ke0.2; 5e-14 / 5e-11 / 2e-5 vs
8e-16 / 5e-11 / 1.5e-4, lab-link): the 1/(1 - v_s^2) of large slopes is resolved better by panels.
tests/test_nlx_fast.py holds both to these figures."""


@dataclass(frozen=True)
class EndConditions:
    """The arm's end conditions as the energies use them: payload mass [kg] and rotary inertia [kg m^2] at the tip,
    root stiffness K_e = K_t l / EI [-], each a number (``of_scene``: the scene's own) or an SX parameter (a model
    on another scene's modes), and which terms exist: ``has_mass``, ``has_inertia`` (a payload term whose value is
    a number 0 is left out), ``clamped`` (no root spring)."""

    mass: float | ca.SX
    inertia: float | ca.SX
    K_e: float | ca.SX
    clamped: bool
    has_mass: bool
    has_inertia: bool

    @classmethod
    def of_scene(cls, scene: Scene) -> "EndConditions":
        pay, root = scene.payload, scene.root
        return cls(pay.mass, pay.inertia, root.K_e, root.clamped, pay.mass > 0, pay.inertia > 0)


@dataclass(frozen=True)
class Mechanics:
    """The mechanics of one configuration as SX, for x = [theta; q] and xd = [theta_dot; q_dot]:
    M xdd + h = -[0; grad_U] + Q. T, U [J]; M (N+1, N+1) [kg m^2] (hub inertia included); h (N+1,) velocity
    terms [N m]; grad_U (N,) = dU/dq [J]; tip_deflection v(l) [m]; tip_shortening u(l) [m]; max_slope_sq the
    largest v_s^2 over the quadrature nodes."""

    T: ca.SX
    U: ca.SX
    M: ca.SX
    h: ca.SX
    grad_U: ca.SX
    tip_deflection: ca.SX
    tip_shortening: ca.SX
    max_slope_sq: ca.SX


@dataclass(frozen=True)
class Energies:
    """Symbolic energies [J] of one configuration: kinetic T (hub + arm + payload), potential U (arm + root),
    and the kinetic energy's ingredients: velocities (2, n) [m/s] of n mass points (arm quadrature nodes, then the
    payload) in arm-frame components, their masses (n,) [kg] (DM, or SX with a parametric payload), and the
    rotary-inertia rates (k,) [rad/s] with their inertias (k,) [kg m^2] (hub, then payload), so that
    T = ½ Σ m |V|² + ½ Σ J ω²."""

    T: ca.SX
    U: ca.SX
    velocities: ca.SX
    masses: ca.DM | ca.SX
    rates: ca.SX
    inertias: ca.SX
    tip_deflection: ca.SX     # v(l) [m], hub frame
    tip_shortening: ca.SX     # u(l) [m]
    tip_slope: ca.SX          # v_s(l) (dimensionless)
    max_slope_sq: ca.SX       # max over the nodes of v_s^2 (validity of NLX needs < 1)


def _shortening(x, level: str):
    """f(v_s) with u = ∫ f(v_s) ds: quartic series (NL4) or exact 1 - sqrt(1 - x^2) without cancellation (NLX)."""
    x2 = x * x
    if level == "NL4":
        return 0.5 * x2 + 0.125 * x2 * x2
    return x2 / (1 + ca.sqrt(1 - x2))


def _curvature_sq(vs, vss, level: str):
    """kappa^2 per spec §2.3: v_ss^2 (LIN), v_ss^2 (1 + v_s^2) (NL4), v_ss^2 / (1 - v_s^2) (NLX)."""
    if level == "LIN":
        return vss * vss
    if level == "NL4":
        return vss * vss * (1 + vs * vs)
    return vss * vss / (1 - vs * vs)


def nlx_tables(tab: QuadratureTables) -> QuadratureTables:
    """The tables NLX integrates on: ``tab`` itself below NLX_PANELS_FROM nodes, else the composite Gauss rule of
    round(n_g / 8) equal panels of NLX_PANEL_NODES nodes (see NLX_PANELS_FROM), its C block lower-triangular
    (full panel weights below the diagonal blocks, each panel's own integration matrix on them)."""
    n_g = tab.zeta.size
    if n_g < NLX_PANELS_FROM:
        return tab
    panels, p = round(n_g / 8), NLX_PANEL_NODES
    z1, w1 = gauss_legendre(p)
    zeta = (np.arange(panels)[:, None] + z1[None, :]).ravel() / panels
    C = np.kron(np.tril(np.ones((panels, panels)), -1), np.tile(w1, (p, 1)) / panels)
    C += np.kron(np.eye(panels), integration_matrix(z1) / panels)
    resample = _interpolation_matrix(tab.zeta, zeta)
    return QuadratureTables(zeta=zeta, w=np.tile(w1, panels) / panels, phi=resample @ tab.phi,
                            dphi=resample @ tab.dphi, ddphi=resample @ tab.ddphi, C=C, phi_tip=tab.phi_tip,
                            dphi_tip=tab.dphi_tip, dphi_root=tab.dphi_root, ddphi_root=tab.ddphi_root)


def _interpolation_matrix(nodes: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(len(points), len(nodes)) values at ``points`` of the polynomial interpolant on ``nodes`` (in [0, 1]), by
    Legendre polynomials (stable): the mode shapes are entire functions, resampled to round-off (tests)."""
    n = nodes.size
    return np.linalg.solve(legendre.legvander(2 * nodes - 1, n - 1).T,
                           legendre.legvander(2 * points - 1, n - 1).T).T


def energies(scene: Scene, tab: QuadratureTables, level: str, q, qd, thd, EI, I_H,
             ends: EndConditions | None = None) -> Energies:
    """Kinetic and potential energy of the flexible arm for level "LIN", "NL4" or "NLX" (spec §3, §6.2); ``ends``
    (default: the scene's own) the payload and root spring."""
    arm, hub = scene.arm, scene.hub
    ends = ends or EndConditions.of_scene(scene)
    l, rho, R = arm.length, arm.rho, hub.radius
    eta = scene.root.eta
    se, ce = np.sin(eta), np.cos(eta)

    v = l * ca.mtimes(ca.DM(tab.phi), q)
    vd = l * ca.mtimes(ca.DM(tab.phi), qd)
    vs = ca.mtimes(ca.DM(tab.dphi), q)
    vss = ca.mtimes(ca.DM(tab.ddphi), q) / l
    s = l * ca.DM(tab.zeta)
    w = ca.DM(tab.w)

    v_t = l * ca.dot(ca.DM(tab.phi_tip), q)
    vd_t = l * ca.dot(ca.DM(tab.phi_tip), qd)
    slope_t = ca.dot(ca.DM(tab.dphi_tip), q)
    if level == "LIN":
        u = ud = ca.SX.zeros(s.shape[0])
        u_t = ud_t = ca.SX(0)
    else:
        f = _shortening(vs, level)
        fd = ca.jtimes(f, q, qd)                       # d f(v_s)/dt, forward AD
        u = l * ca.mtimes(ca.DM(tab.C), f)
        ud = l * ca.mtimes(ca.DM(tab.C), fd)
        u_t = l * ca.dot(w, f)
        ud_t = l * ca.dot(w, fd)

    def velocity(vv, vvd, ss, uu, uud):
        return ca.horzcat(R * thd * se - uud - thd * vv, R * thd * ce + vvd + thd * (ss - uu)).T

    V = [velocity(v, vd, s, u, ud)]
    masses = [ca.DM(rho * l * tab.w)]
    rates, inertias = [thd], [I_H]
    if ends.has_mass:
        V.append(velocity(v_t, vd_t, l, u_t, ud_t))
        masses.append(ends.mass)
    if ends.has_inertia:
        slope_rate = ca.dot(ca.DM(tab.dphi_tip), qd)
        rates.append(thd + (slope_rate if level == "LIN" else slope_rate / ca.sqrt(1 - slope_t**2)))
        inertias.append(ends.inertia)
    V, masses = ca.horzcat(*V), ca.vertcat(*masses)
    rates, inertias = ca.vertcat(*rates), ca.vertcat(*inertias)
    T = 0.5 * ca.dot(masses, ca.sum1(V * V).T) + 0.5 * ca.dot(inertias, rates * rates)

    U = 0.5 * EI * l * ca.dot(w, _curvature_sq(vs, vss, level))
    if not ends.clamped:
        K_t = ends.K_e * EI / l
        slope_0 = ca.dot(ca.DM(tab.dphi_root), q)
        psi_0 = ca.asin(slope_0) if level == "NLX" else slope_0
        U += 0.5 * K_t * psi_0**2

    return Energies(T=T, U=U, velocities=V, masses=masses, rates=rates, inertias=inertias, tip_deflection=v_t, tip_shortening=u_t, tip_slope=slope_t,
                    max_slope_sq=max_slope_sq(tab, q))


def max_slope_sq(tab: QuadratureTables, q) -> ca.SX:
    """max over the quadrature nodes of v_s^2 (the validity measure of every flexible level)."""
    vs = ca.mtimes(ca.DM(tab.dphi), q)
    return ca.mmax(vs * vs)


def quadrature_mechanics(scene: Scene, tab: QuadratureTables, level: str, q, qd, thd, EI, I_H,
                         ends: EndConditions | None = None, panels: bool = True) -> Mechanics:
    """Mechanics of level "LIN", "NL4" or "NLX" from the quadrature energies and Kane's form (_inertia_terms);
    NLX on ``nlx_tables(tab)`` (``panels=False``: on ``tab`` itself, the single-rule form it replaces)."""
    if level == "NLX" and panels:
        tab = nlx_tables(tab)
    en = energies(scene, tab, level, q, qd, thd, EI, I_H, ends)
    M, h = _inertia_terms(en, q, qd, thd, ca.vertcat(thd, qd))
    return Mechanics(T=en.T, U=en.U, M=M, h=h, grad_U=ca.gradient(en.U, q), tip_deflection=en.tip_deflection,
                     tip_shortening=en.tip_shortening, max_slope_sq=en.max_slope_sq)


def _inertia_terms(en, q, qd, thd, xd):
    """Mass matrix M(q) and velocity terms h(q, xd) of the kinetic energy, by AD of the point velocities.

    These are Kane's form of the Euler–Lagrange equations of T = ½ Σ m |V|² + ½ Σ J ω² (identical to
    d/dt dT/dxd - dT/dx, see tests): with A = dV/dxd (AD), the inertial acceleration of a point is
    A xdd + (dA/dt) xd + theta_dot x V (the arm frame turns at theta_dot), so that
    M = Aᵀ m A + Bᵀ J B and h = Aᵀ m ((dA/dt) xd + theta_dot x V) + Bᵀ J (dB/dt) xd, with B = dω/dxd.
    This avoids second derivatives of the Lagrangian and keeps the expression graph small.
    """
    V = en.velocities
    v = ca.vec(V)                                     # [Vx_1, Vy_1, Vx_2, Vy_2, ...]
    m = ca.vec(ca.repmat(en.masses.T, 2, 1))          # [m_1, m_1, m_2, m_2, ...], as v
    A = ca.jacobian(v, xd)
    acc = ca.jtimes(v, q, qd) + ca.vec(ca.vertcat(-thd * V[1, :], thd * V[0, :]))
    B = ca.jacobian(en.rates, xd)
    J = en.inertias
    M = ca.mtimes(A.T, A * ca.repmat(m, 1, A.shape[1])) + ca.mtimes(B.T, B * ca.repmat(J, 1, B.shape[1]))
    h = ca.mtimes(A.T, m * acc) + ca.mtimes(B.T, J * ca.jtimes(en.rates, q, qd))
    return M, h
