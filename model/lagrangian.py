"""Kinematics and energies of the arm as CasADi SX expressions, one evaluation for any number of modes (spec §6.2).

Everything is written once for the flexible levels LIN, NL4 and NLX; the level only picks the shortening function
``f``, the curvature and the root-spring and payload-rotation forms. Integrals over the span use the Gauss rule of
the quadrature tables; the cumulative shortening integral u(ζ_k) = l ∫_0^ζ_k f(v_s) dχ uses the spectral
integration matrix ``C`` of those tables (the cheaper variant of the nested rule in spec §6.1). This quadrature
form is the reference of every level; ``model.modal_form`` expands the polynomial levels into monomials.

Symbols (SX column vectors): ``q`` and ``qd`` (N,) modal coordinates and rates (dimensionless, 1/s),
``thd`` hub rate [rad/s]; parameters ``EI`` [N m^2] and ``I_H`` (hub + rotor inertia) [kg m^2].
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .modes import QuadratureTables
from .scene import Scene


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
    payload) in arm-frame components, their masses (n,) [kg], and the rotary-inertia rates (k,) [rad/s] with their
    inertias (k,) [kg m^2] (hub, then payload), so that T = ½ Σ m |V|² + ½ Σ J ω²."""

    T: ca.SX
    U: ca.SX
    velocities: ca.SX
    masses: np.ndarray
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


def energies(scene: Scene, tab: QuadratureTables, level: str, q, qd, thd, EI, I_H) -> Energies:
    """Kinetic and potential energy of the flexible arm for level "LIN", "NL4" or "NLX" (spec §3, §6.2)."""
    arm, hub, pay = scene.arm, scene.hub, scene.payload
    l, rho, R = arm.length, arm.rho, hub.radius
    eta = scene.root.eta
    se, ce = np.sin(eta), np.cos(eta)

    v = l * ca.mtimes(ca.DM(tab.phi), q)
    vd = l * ca.mtimes(ca.DM(tab.phi), qd)
    vs = ca.mtimes(ca.DM(tab.dphi), q)
    vsd = ca.mtimes(ca.DM(tab.dphi), qd)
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
    masses = [rho * l * tab.w]
    rates, inertias = [thd], [I_H]
    if pay.mass > 0:
        V.append(velocity(v_t, vd_t, l, u_t, ud_t))
        masses.append([pay.mass])
    if pay.inertia > 0:
        slope_rate = ca.dot(ca.DM(tab.dphi_tip), qd)
        rates.append(thd + (slope_rate if level == "LIN" else slope_rate / ca.sqrt(1 - slope_t**2)))
        inertias.append(pay.inertia)
    V, masses = ca.horzcat(*V), np.concatenate(masses)
    rates, inertias = ca.vertcat(*rates), ca.vertcat(*inertias)
    T = 0.5 * ca.dot(ca.DM(masses), ca.sum1(V * V).T) + 0.5 * ca.dot(inertias, rates * rates)

    U = 0.5 * EI * l * ca.dot(w, _curvature_sq(vs, vss, level))
    if not scene.root.clamped:
        K_t = scene.root.K_e * EI / l
        slope_0 = ca.dot(ca.DM(tab.dphi_root), q)
        psi_0 = ca.asin(slope_0) if level == "NLX" else slope_0
        U += 0.5 * K_t * psi_0**2

    return Energies(T=T, U=U, velocities=V, masses=masses, rates=rates, inertias=inertias, tip_deflection=v_t, tip_shortening=u_t, tip_slope=slope_t,
                    max_slope_sq=max_slope_sq(tab, q))


def max_slope_sq(tab: QuadratureTables, q) -> ca.SX:
    """max over the quadrature nodes of v_s^2 (the validity measure of every flexible level)."""
    vs = ca.mtimes(ca.DM(tab.dphi), q)
    return ca.mmax(vs * vs)


def quadrature_mechanics(scene: Scene, tab: QuadratureTables, level: str, q, qd, thd, EI, I_H) -> Mechanics:
    """Mechanics of level "LIN", "NL4" or "NLX" from the quadrature energies and Kane's form (_inertia_terms)."""
    en = energies(scene, tab, level, q, qd, thd, EI, I_H)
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
    m = ca.DM(np.repeat(en.masses, 2))
    A = ca.jacobian(v, xd)
    acc = ca.jtimes(v, q, qd) + ca.vec(ca.vertcat(-thd * V[1, :], thd * V[0, :]))
    B = ca.jacobian(en.rates, xd)
    J = en.inertias
    M = ca.mtimes(A.T, A * ca.repmat(m, 1, A.shape[1])) + ca.mtimes(B.T, B * ca.repmat(J, 1, B.shape[1]))
    h = ca.mtimes(A.T, m * acc) + ca.mtimes(B.T, J * ca.jtimes(en.rates, q, qd))
    return M, h
