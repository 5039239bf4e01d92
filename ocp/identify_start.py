"""The start of an identification's least squares from the spectrum (``spectral_start``), and the spectral
first-mode frequency of a measured column (``band_peak`` in its ``vibration_window``).

Single shooting is non-convex in the frequencies: a start more than ~1/(4 f T_data) off in a mode's frequency
(1 % for 9 Hz over 6 s) can lock onto a wrong phase, and Gauss-Newton crawls along the curved valley of EI
against K_e at constant f1. The start is therefore taken from the spectrum: K_e from the ratio f2/f1 of the first
two peaks, then EI from f1 ~ sqrt(EI) (exact for the arm at fixed K_e = K_t l / EI), each measured in the data and
in the initial model's simulation by the same estimator. On em-Ke0.2 with EI 10 % and K_e 25 % off this lands
within 1 % and the fit takes 6 iterations instead of 10-23.
"""

from __future__ import annotations

import math

import numpy as np

from model.analysis import coupled_frequencies, first_frequency_hz
from model.dynamics import build_model
from model.scene import Scene
from model.simulate import simulate
from ocp.identify_residuals import FitProblem
from ocp.measurements import Measurements
from ocp.spectra import peak_frequency, spectrum

SPECTRAL_BAND = (0.5, 1.5)  # the first-mode peak is searched in this band around the initial model's f1
SECOND_MODE_BAND = (0.75, 1.35)  # ... the second mode's around its f2 (below the third mode's in every preset)
RINGDOWN_PERIODS = 10       # a free ring-down of at least this many first-mode periods is the spectral window


def band_peak(t: np.ndarray, y: np.ndarray, f_guess: float, band=SPECTRAL_BAND) -> float | None:
    """The largest spectral peak [Hz] of y(t) in band x f_guess (Hann window, linear trend removed)."""
    f, amp = spectrum(t, y)
    inside = f <= band[1] * f_guess
    return peak_frequency(f[inside], amp[inside], f_min=band[0] * f_guess)


def vibration_window(data: Measurements, column: str, scene: Scene, f_guess: float,
                     rtol: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """The part of a measured column where the arm's vibration dominates: the free ring-down after the drive's
    last change (|u - u_end| > 1e-3 of its peak) when it lasts RINGDOWN_PERIODS periods of f_guess [Hz]; else
    the whole record minus the RIGID model's simulation of the drive (the slew, whose spectrum would leak over
    the first mode). Returns (t [s], y) of the window."""
    u = data.drive.values
    moving = np.flatnonzero(np.any(np.abs(u - u[-1]) > 1e-3 * np.max(np.abs(u)), axis=1))
    t_quiet = data.t[moving[-1] + 1] if moving.size and moving[-1] + 1 < data.t.size else data.t[-1]
    if (data.t[-1] - t_quiet) * f_guess >= RINGDOWN_PERIODS:
        window = data.t >= t_quiet
        return data.t[window], data[column][window]
    rigid = simulate(scene.with_model(rigid=True), data.drive, float(data.t[-1]), t_out=data.t, rtol=rtol)
    slew = rigid[column] if column in rigid.state_names + rigid.output_names else 0.0
    return data.t, data[column] - slew


def spectral_start(problem: FitProblem, z0: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """z0 with EI (and root.K_e, when both are fitted) moved to match the data's spectral peaks.

    The first two modes' peaks are read from the data and from the initial model's simulation in the same
    column and window (``vibration_window``), so that the estimator's biases cancel in their ratios. K_e
    first: the frequency ratio f2/f1 depends on K_e alone (at a fixed payload), so the free-hub ratio of the
    model is solved (secant in log K_e) for the initial model's ratio times the data's over the initial
    simulation's. Then EI by f1 ~ sqrt(EI) (exact for the arm at fixed K_e = K_t l / EI)."""
    names = [f.name for f in problem.fields]
    data, z = problem.data, z0.copy()
    column = next((c for c in ("tip_deflection", "current", "theta_dot", "theta") if c in data.columns))
    scene0 = problem.scene_at(z0)
    f1_0 = first_frequency_hz(scene0)
    sim = Measurements(data.t, data.drive, (column,), problem.predicted(z0)[:, [data.columns.index(column)]])
    peaks = {}
    for label, src in (("data", data), ("model", sim)):
        t, y = vibration_window(src, column, scene0, f1_0, problem.rtol)
        peaks[label] = (band_peak(t, y, f1_0), None)
        if "root.K_e" in names and scene0.model.modes >= 2:
            peaks[label] = (peaks[label][0], band_peak(t, y, first_frequency_hz(scene0, 1), SECOND_MODE_BAND))
    (f1_d, f2_d), (f1_m, f2_m) = peaks["data"], peaks["model"]
    if not (f1_d and f1_m):
        return z0, [f"spectral start: no first-mode peak in {column} near {f1_0:.4g} Hz, kept the scene's values"]
    notes = []
    if f2_d and f2_m:
        k = names.index("root.K_e")
        fk = problem.fields[k]
        target = _mode_ratio(scene0) * (f2_d / f1_d) / (f2_m / f1_m)
        K_e = _solve_ratio(scene0, target, fk.lo, fk.hi)
        z[k] = fk.z(K_e)
        scale_f1 = first_frequency_hz(scene0) / first_frequency_hz(scene0.replace("root.K_e", K_e))
        notes.append(f"K_e start from f2/f1 = {f2_d / f1_d:.5g} in the {column} data ({f2_m / f1_m:.5g} in the "
                     f"initial model): K_e = {K_e:.5g}")
    else:
        scale_f1 = 1.0
    if "arm.EI" in names:
        k = names.index("arm.EI")
        fk = problem.fields[k]
        factor = (f1_d / f1_m * scale_f1) ** 2
        z[k] = fk.z(np.clip(fk.value(z0[k]) * factor, fk.lo, fk.hi))
        notes.append(f"EI start from the {column} spectrum: f1 {f1_d:.5g} Hz in the data, {f1_m:.5g} Hz in the "
                     f"initial model -> EI x {factor:.4g}")
    return z, notes


def _mode_ratio(scene: Scene) -> float:
    w = coupled_frequencies(build_model(scene))
    return float(w[1] / w[0])


def _solve_ratio(scene: Scene, target: float, lo: float, hi: float, iterations: int = 8) -> float:
    """K_e in [lo, hi] whose free-hub f2/f1 is ``target`` (secant in log K_e from the scene's K_e)."""
    x0 = math.log(scene.root.K_e)
    g0 = _mode_ratio(scene) - target
    x1 = x0 + 0.05
    for _ in range(iterations):
        g1 = _mode_ratio(scene.replace("root.K_e", math.exp(x1))) - target
        if g1 == g0 or abs(g1) < 1e-6 * target:
            break
        x0, x1, g0 = x1, float(np.clip(x1 - g1 * (x1 - x0) / (g1 - g0), math.log(lo), math.log(hi))), g1
    return math.exp(x1)
