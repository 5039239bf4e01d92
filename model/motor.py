"""The DC motor of spec §8 and the rigid-hub inverse of §9: the motor's equations, written once.

Constants at the hub (gear ratio n, efficiency eta): torque constant k_t = n eta K_m [N m/A], back-emf constant
k_e = n K_b [V s/rad]. Every function is plain arithmetic, so it takes numbers, numpy arrays (any shape, the
result broadcast) or CasADi expressions alike: the equations of motion (``model.dynamics``), the linear model of
``model.fidelity``, the inverse design (``ocp.inverse``) and the rest-angle check (``ocp.verify``) share them.
"""

from __future__ import annotations


def torque_constant(K_m, gear_ratio, efficiency):
    """k_t = n eta K_m: hub torque per armature ampere [N m/A]."""
    return gear_ratio * efficiency * K_m


def emf_constant(K_b, gear_ratio):
    """k_e = n K_b: back-emf per hub rad/s [V s/rad]."""
    return gear_ratio * K_b


def current_rate(voltage, current, theta_dot, R_a, L_a, k_e):
    """di/dt = (V - R_a i - k_e theta_dot) / L_a [A/s]: the armature circuit (MOTOR-L)."""
    return (voltage - R_a * current - k_e * theta_dot) / L_a


def resistive_current(voltage, theta_dot, R_a, k_e):
    """i = (V - k_e theta_dot) / R_a [A]: the circuit without inductance (MOTOR-0, L_a -> 0)."""
    return (voltage - k_e * theta_dot) / R_a


def resistive_coefficients(R_a, k_t, k_e):
    """MOTOR-0's hub torque k_t i = g V - c theta_dot as (g, c): g = k_t / R_a [N m/V] and the back-emf's damping
    through the resistance c = k_t k_e / R_a [N m s/rad]."""
    return k_t / R_a, k_t * k_e / R_a


def rigid_torque(J, B, theta_dot, theta_ddot):
    """T = J theta_ddot + B theta_dot [N m]: the hub torque that makes a rigid arm of inertia J [kg m^2] with
    friction B [N m s/rad] follow theta (spec §9). Its rate is rigid_torque(J, B, theta_ddot, theta_dddot)."""
    return J * theta_ddot + B * theta_dot


def voltage(current, current_rate, theta_dot, R_a, L_a, k_e):
    """V = R_a i + L_a di/dt + k_e theta_dot [V]: the circuit solved for the voltage (the inverse design)."""
    return R_a * current + L_a * current_rate + k_e * theta_dot


def rest_angle(theta, momentum, B, current=0.0, R_a=1.0, L_a=0.0, k_t=0.0, k_e=0.0):
    """theta_rest = theta + (H + k_t L_a i / R_a) / (B + k_t k_e / R_a) [rad] (spec §9 property 2): the angle at
    which the hub comes to rest from hub angle theta [rad], angular momentum H [kg m^2/s] and current i [A] once
    the drive is zero. The defaults are no motor (a torque drive): theta + H / B."""
    return theta + (momentum + k_t * L_a * current / R_a) / (B + resistive_coefficients(R_a, k_t, k_e)[1])
