"""Statistics of an identification at the optimum: the covariance of the scaled unknowns (``covariance``), which
fields the data determine (``identifiability``), and the first coupled frequency with its std (``f1_with_std``).

The statistical covariance is (J^T W J)^-1, W = diag(1/sigma_c^2), from the central-difference Jacobian at the
optimum, or the Newey-West sandwich over two first-mode periods where that is larger (a model that is not the
data's leaves smooth, correlated residuals, for which (J^T W J)^-1 claims far too much). A field is *not
identifiable* when the data hardly constrain it (std > MAX_RELATIVE_STD of its value) or when J^T W J is singular
in its direction (it has no effect, or only a combination with another field has); the reason names a correlated
partner.
"""

from __future__ import annotations

import math

import numpy as np

from model.analysis import first_frequency_hz
from model.scene import Scene
from ocp.identify_residuals import FD_STEP

MAX_RELATIVE_STD = 0.25     # std above a quarter of the value (or of the scale of a zero value): not identifiable
MAX_CORRELATION = 0.999     # |correlation| above this, a poorly determined field is named with its partner
HAC_PERIODS = 2.0           # Newey-West lag of the covariance: two first-mode periods (the residuals' correlation)
SINGULAR = 1e-7             # eigenvalues of the correlation form of J^T W J below SINGULAR x the largest are null
                            # directions: the central-difference Jacobian is accurate to ~1e-3 (COV_STEP of
                            # ocp.identify), so an exactly dependent pair of columns shows an eigenvalue ratio of up
                            # to ~(1e-3)^2


def covariance(J: np.ndarray, r: np.ndarray, m: int, lag: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """std (nf,), correlation (nf, nf) and a null-direction flag (nf,) of the unknowns z.

    J (N, nf): the weighted residual Jacobian; r (N,): the weighted residuals, sample-major over m columns.
    Classical: C = (J^T J)^-1 (weights 1/sigma). Residuals of a model that is not the data's (fewer modes, another
    shortening) are not white: they are smooth, correlated over a vibration period, and C then claims far too
    much. So C is also estimated by the sandwich (J^T J)^-1 S (J^T J)^-1 with S the Newey-West (Bartlett kernel,
    ``lag`` samples) long-run covariance of the per-sample scores g_k = sum_c J_kc r_kc; each field keeps the
    larger of the two variances. J^T J is inverted by eigen-decomposition: a direction whose eigenvalue is below
    SINGULAR x the largest has infinite variance (fields with a component in it are flagged)."""
    H = J.T @ J
    d = np.sqrt(np.diag(H))
    dead = d <= 1e-300                       # a field that moves no residual at all
    dn = np.where(dead, 1.0, d)
    lam, V = np.linalg.eigh(H / np.outer(dn, dn))
    null_dirs = lam <= SINGULAR * max(float(lam[-1]), 1e-300)     # a dead field's eigenvalue is 0
    inv = np.where(null_dirs, 0.0, 1.0 / np.where(null_dirs, 1.0, lam))
    Hinv = (V * inv) @ V.T / np.outer(dn, dn)
    g = (J * r[:, None]).reshape(-1, m, J.shape[1]).sum(axis=1)
    S = g.T @ g
    for lag_k in range(1, min(lag, g.shape[0] - 1) + 1):
        G = g[lag_k:].T @ g[:-lag_k]
        S += (1.0 - lag_k / (lag + 1.0)) * (G + G.T)
    C = Hinv @ S @ Hinv
    inflate = np.sqrt(np.maximum(1.0, np.diag(Hinv) / np.maximum(np.diag(C), 1e-300)))
    C = C * np.outer(inflate, inflate)
    null = np.any(np.abs(V[:, null_dirs]) > 1e-3, axis=1) | dead
    std = np.sqrt(np.clip(np.diag(C), 0.0, None))
    std[null] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = C / np.outer(std, std)
    if null_dirs.any():         # in a null direction the fields move together: the direction's cosines say how
        v = V[:, null_dirs][:, 0]
        corr = np.where(np.outer(null, null), np.sign(np.outer(v, v)), corr)
    np.fill_diagonal(corr, 1.0)
    return std, np.nan_to_num(corr, nan=0.0), null


def identifiability(fields, values, std, corr, null) -> tuple[dict, list[str]]:
    """{field name: identifiable} and the reasons "name (why)" of the fields that are not: in a null direction
    of J^T W J (or std not finite), naming the partner of a singular pair, or std above MAX_RELATIVE_STD of the
    value (of the scale of a zero value), naming a partner with |correlation| above MAX_CORRELATION. fields: the
    FitFields; values, std (nf,) [field units]; corr (nf, nf); null (nf,): flags from ``covariance``."""
    identifiable = {}
    reasons = []
    for k, f in enumerate(fields):
        size = abs(values[k]) if values[k] != 0 else f.scale
        why = None
        if null[k] or not np.isfinite(std[k]):
            partner = [fields[j].name for j in range(len(fields)) if j != k and null[j] and abs(corr[k, j]) == 1]
            why = ((f"only a combination with {', '.join(partner)} is determined" if partner
                    else "no effect on the measured columns") + ": J^T W J is singular")
        elif std[k] > MAX_RELATIVE_STD * size:
            partner = [fields[j].name for j in range(len(fields))
                       if j != k and abs(corr[k, j]) > MAX_CORRELATION]
            why = f"relative std {std[k] / size:.3g}" + (
                f"; |correlation| > {MAX_CORRELATION} with {', '.join(partner)}: only a combination is determined"
                if partner else "")
        identifiable[f.name] = why is None
        if why:
            reasons.append(f"{f.name} ({why})")
    return identifiable, reasons


def f1_with_std(scene: Scene, fields, values, std, corr, null) -> tuple[float | None, float | None]:
    """First coupled frequency [Hz] of the identified scene and its std by the delta method (forward differences
    of the frequency over each field); None for a rigid scene, std None when a field is in a null direction."""
    if scene.model.rigid:
        return None, None
    f1 = first_frequency_hz(scene)
    if np.any(null):
        return f1, None
    grad = np.zeros(len(fields))
    for k, f in enumerate(fields):
        h = FD_STEP * f.scale
        v = values[k] + h if values[k] + h <= f.hi else values[k] - h
        grad[k] = (first_frequency_hz(scene.replace(f.name, float(v))) - f1) / (v - values[k])
    cov = np.outer(std, std) * corr
    return f1, float(math.sqrt(max(grad @ cov @ grad, 0.0)))
