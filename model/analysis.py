"""Derived figures of a scene: rigid inertia, hub-locked, coupled (free-hub) and drive-connected modes."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg

from .dynamics import Model, build_model
from .modal import hub_locked_omega
from .scene import Scene, scene_to_dict


def hub_locked_frequencies(model: Model) -> np.ndarray:
    """omega_i = P_i^2 sqrt(EI / (rho l^4)) [rad/s] of the hub-locked, non-rotating arm, shape (N,)."""
    arm = model.scene.arm
    return hub_locked_omega(model.modes.P, arm.EI, arm.rho, arm.length)


def coupled_frequencies(model: Model, p=None) -> np.ndarray:
    """Natural frequencies [rad/s] of the free-hub arm linearised about rest (motor disconnected), shape (N,).

    Eigenvalues of K0 z = omega^2 M0 z for z = [theta; q]; the rigid-body mode (omega = 0) is dropped.
    """
    M0, K0 = (np.array(a) for a in model.linearization(model.p if p is None else p))
    w2 = np.sort(scipy.linalg.eigh(K0, M0, eigvals_only=True))[1:]
    return np.sqrt(np.clip(w2, 0.0, None))


def first_frequency_hz(scene: Scene, mode: int = 0) -> float | None:
    """The coupled (free-hub) natural frequency [Hz] of mode ``mode`` (0: the first) of the scene's model, the
    f1 of studies, meshes and identification; None for a rigid arm. (The shapers are tuned to the drive-connected
    mode instead, ``drive_modes``: what rings after a slew with the motor in the loop.)"""
    if scene.model.rigid:
        return None
    return float(coupled_frequencies(build_model(scene))[mode]) / (2 * math.pi)


@dataclass(frozen=True, eq=False)
class DriveModes:
    """Oscillatory modes of the arm at rest with its drive connected, each array shape (n,), by natural frequency.

    ``frequency_hz``: damped frequency Im(lambda) / 2 pi [Hz] (what the arm rings at);
    ``natural_frequency_hz``: undamped natural frequency |lambda| / 2 pi [Hz];
    ``damping_ratio``: -Re(lambda) / |lambda| [-]; ``drive``: the scene's drive kind.
    """

    frequency_hz: np.ndarray
    natural_frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    drive: str


def drive_modes(model: Model, p=None) -> DriveModes:
    """Modes of ``model.ode`` linearised at ``model.rest_state()`` with input u = 0, parameters ``p`` (``model.p``).

    u = 0 is the drive as it is after a slew: a voltage drive short-circuits the motor through R_a (back-emf and,
    with inductance, the current state included), a torque drive applies no torque, an angle drive holds the hub;
    friction B and modal damping act as in the model. Real poles (the hub and electrical poles, overdamped
    modes) are left out. States whose Jacobian column is exactly zero (the cyclic hub angle; the hub rate when
    nothing depends on it) are integrators with an exact zero eigenvalue: they are removed before the
    eigenvalue problem, since a double zero eigenvalue would split by round-off into a spurious slow pair.
    """
    A, _ = rest_linearization(model, None, p)
    keep = np.ones(model.nx, dtype=bool)
    while True:
        idle = np.flatnonzero(keep)[~A[np.ix_(keep, keep)].any(axis=0)]
        if idle.size == 0:
            break
        keep[idle] = False
    lam = np.linalg.eigvals(A[np.ix_(keep, keep)])
    lam = lam[lam.imag > 0.0]          # LAPACK returns real eigenvalues of a real matrix with imag exactly 0
    lam = lam[np.argsort(np.abs(lam))]
    return DriveModes(lam.imag / (2 * math.pi), np.abs(lam) / (2 * math.pi), -lam.real / np.abs(lam),
                      model.scene.drive.kind)


def rest_linearization(model: Model, output: str | None, p=None) -> tuple[np.ndarray, np.ndarray | None]:
    """(A (nx, nx), c (nx,)): ``model.ode``'s Jacobian and the gradient of output ``output`` in the state (None
    without an output), both at ``model.rest_state()`` with input u = 0 (the arm after a slew, as
    ``drive_modes`` says), parameters ``p``."""
    p = model.p if p is None else p
    x0, u0 = model.rest_state(), np.zeros(model.nu)
    A = np.array(_state_jacobian(model.ode, "xdot")(x0, u0, p))
    if output is None:
        return A, None
    return A, np.array(_state_jacobian(model.output, "y")(x0, u0, p))[model.output_index(output)]


@functools.lru_cache(maxsize=64)
def _state_jacobian(fn: ca.Function, out: str) -> ca.Function:
    """(x, u, p) -> d out / dx of ``fn``, built once a Function (a model structure's, shared by its samples)."""
    return fn.factory(f"{fn.name()}_jac_x", ["x", "u", "p"], [f"jac:{out}:x"])


def residual_gramian(model: Model, horizon: float, output: str = "tip_deflection", p=None) -> np.ndarray:
    """Q (nx, nx), symmetric: x' Q x = int_0^horizon y(t)^2 dt [(output unit)^2 s], y = ``output`` (the tip
    deflection [m]) of the free response from state x of the model linearised at rest with u = 0
    (``rest_linearization``). After a slew ending in state x(T), with horizon T, this is the squared L2 norm of
    the residual a verification measures over [T, 2T], to first order in x(T).

    Van Loan's block exponential on a step small enough for it (h |A| <= 1: the electrical pole makes A stiff,
    and the block holds -A'), then doubled up to the horizon: Q(2h) = Q(h) + e^{A'h} Q(h) e^{Ah}. Exact to
    round-off for any A (integrators, the electrical pole), horizon >= 0."""
    if not (math.isfinite(horizon) and horizon >= 0.0):
        raise ValueError(f"horizon = {horizon!r}: must be finite and >= 0")
    A, c = rest_linearization(model, output, p)
    n = A.shape[0]
    doublings = max(0, math.ceil(math.log2(max(horizon * np.linalg.norm(A, 1), 1.0))))
    h = horizon / 2.0 ** doublings
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n], block[:n, n:], block[n:, n:] = -A.T, np.outer(c, c), A
    F = scipy.linalg.expm(block * h)
    Phi, Q = F[n:, n:], F[n:, n:].T @ F[:n, n:]
    for _ in range(doublings):
        Q = Q + Phi.T @ Q @ Phi
        Phi = Phi @ Phi
    return (Q + Q.T) / 2.0


def describe(scene: Scene) -> dict:
    """The resolved scene and its derived figures (the ``flexarm show --json`` object)."""
    out = {"scene": scene_to_dict(scene), "name": scene.name, "level": scene.model.level,
           "inertia_total": scene.inertia_total, "modes": []}
    if scene.model.rigid:
        return out
    model = build_model(scene)
    locked = hub_locked_frequencies(model)
    coupled = coupled_frequencies(model)
    for k, (P, w, wc) in enumerate(zip(model.modes.P, locked, coupled)):
        out["modes"].append({"mode": k + 1, "P": float(P), "omega_rad_s": float(w), "f_hz": float(w / (2 * math.pi)),
                             "coupled_omega_rad_s": float(wc), "coupled_f_hz": float(wc / (2 * math.pi))})
    return out
