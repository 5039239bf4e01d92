"""Derived figures of a scene: rigid inertia, hub-locked and coupled (free-hub) natural frequencies."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .dynamics import Model, build_model
from .scene import Scene, scene_to_dict


def hub_locked_frequencies(model: Model) -> np.ndarray:
    """omega_i = P_i^2 sqrt(EI / (rho l^4)) [rad/s] of the hub-locked, non-rotating arm, shape (N,)."""
    arm = model.scene.arm
    return model.modes.P**2 * math.sqrt(arm.EI / (arm.rho * arm.length**4))


def coupled_frequencies(model: Model, p=None) -> np.ndarray:
    """Natural frequencies [rad/s] of the free-hub arm linearised about rest (motor disconnected), shape (N,).

    Eigenvalues of K0 z = omega^2 M0 z for z = [theta; q]; the rigid-body mode (omega = 0) is dropped.
    """
    M0, K0 = (np.array(a) for a in model.linearization(model.p if p is None else p))
    w2 = np.sort(scipy.linalg.eigh(K0, M0, eigvals_only=True))[1:]
    return np.sqrt(np.clip(w2, 0.0, None))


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
