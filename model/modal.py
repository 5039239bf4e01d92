"""Dimensional figures of the assumed modes: hub-locked frequencies (spec §0, §6.4) and modal damping (§6.6).

Plain arithmetic (CasADi's sqrt takes numbers too), so each takes numbers, numpy arrays or CasADi expressions:
the equations of motion (``model.dynamics``, EI a parameter) and the numeric figures (``model.analysis``,
``model.fidelity``) share them.
"""

from __future__ import annotations

import casadi as ca


def hub_locked_omega(P, EI, rho, length):
    """omega_i = P_i^2 sqrt(EI / (rho l^4)) [rad/s] of the hub-locked, non-rotating arm: P (N,) the modes'
    frequency parameters [-], EI [N m^2], rho [kg/m], length l [m]; shape (N,) (an (N, 1) expression for a
    symbolic EI)."""
    return P**2 * ca.sqrt(EI / (rho * length**4))


def modal_damping(damping, omega, mass, length):
    """c_i = 2 zeta omega_i m_A l^2 [kg m^2/s]: the damping coefficients C_q = diag(c) of the mass-normalised
    modes (Q_q = -C_q q_dot) for the damping ratio zeta [-], omega (N,) [rad/s], arm mass m_A [kg], length l [m]."""
    return 2 * damping * omega * mass * length**2
