"""Shared helpers of the paper-reproduction scripts (``reproduce_jsv2001.py``, ``reproduce_electromechanical.py``).

No physics here: runs go through ``ocp.inverse`` (rigid inverse-dynamics design), ``ocp.verify`` (simulation and
the spec §10.3 metrics) and ``model.analysis`` (natural frequencies). This module adds a few signal statistics
over the residual window [T, 2T], compact multi-panel figures in the papers' layout, and JSON output.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:          # runnable from the repo root without installing
    sys.path.insert(0, str(ROOT))

from model.analysis import coupled_frequencies, hub_locked_frequencies  # noqa: E402
from model.dynamics import build_model  # noqa: E402
from ocp.report import write_summary  # noqa: E402
from ocp.spectra import spectrum  # noqa: E402
from ocp.verify import Verification, verify  # noqa: E402

OUT = ROOT / "docs" / "figures" / "reproduction"
DPI = 110
SIM = {"rtol": 1e-10, "atol": 1e-12}   # tight: the 1 m residuals are micrometres
UNITS = {"theta": "rad", "theta_dot": "rad/s", "tip_deflection": "m", "current": "A", "voltage": "V",
         "torque": "N m"}
LABELS = {"theta": "hub angle", "theta_dot": "hub velocity", "tip_deflection": "tip deflection",
          "current": "armature current", "voltage": "voltage", "torque": "hub torque"}


def run(scene, signal, T: float, theta_T: float) -> Verification:
    """Simulate ``signal`` on ``scene`` over [0, 2T] at the scripts' tolerances (``ocp.verify.verify``)."""
    return verify(scene, signal, T, theta_T, **SIM)


def first_frequencies(scene) -> dict:
    """Hub-locked and coupled (free hub, motor disconnected) first natural frequencies [Hz] of the scene."""
    model = build_model(scene)
    return {"hub_locked_f1_hz": float(hub_locked_frequencies(model)[0] / (2 * math.pi)),
            "coupled_f1_hz": float(coupled_frequencies(model)[0] / (2 * math.pi))}


def _window(traj, T: float):
    return (traj.t >= T - 1e-9) & (traj.t <= 2 * T + 1e-9)


def _has(traj, name: str) -> bool:
    return name in traj.state_names + traj.output_names + traj.input_names


def spectral_peak(v: Verification, name: str, f_mark: float | None) -> float | None:
    """Amplitude of ``name``'s spectrum over [T, 2T] at the marked frequency (ocp.spectra.spectrum), or None."""
    if f_mark is None or not _has(v.trajectory, name):
        return None
    w = _window(v.trajectory, v.T)
    f, amp = spectrum(v.trajectory.t[w], v.trajectory[name][w])
    return float(np.interp(f_mark, f, amp))


def record(v: Verification, reference: Verification | None = None) -> dict:
    """The numbers reported for one run: ``Verification.to_dict()`` plus window statistics over [T, 2T].

    Added: half peak-to-peak of theta, theta_dot and current over [T, 2T]; mean(theta) - theta_T there; max
    theta_dot and max |tip| over [0, 2T]; spectral amplitudes at the dominant residual frequencies; and, given a
    ``reference`` run (the rigid model), max |theta - theta_ref| and the extremes of theta_dot - theta_dot_ref.
    """
    tr, T = v.trajectory, v.T
    w = _window(tr, T)
    out = v.to_dict()
    out.update(
        theta_residual_amplitude=float(np.ptp(tr["theta"][w]) / 2),
        theta_dot_residual_amplitude=float(np.ptp(tr["theta_dot"][w]) / 2),
        mean_angle_error_residual=float(np.mean(tr["theta"][w]) - v.theta_T),
        max_theta_dot=float(np.max(tr["theta_dot"])),
        max_abs_tip_deflection=float(np.max(np.abs(tr["tip_deflection"]))) if _has(tr, "tip_deflection") else 0.0,
        tip_spectral_peak=spectral_peak(v, "tip_deflection", v.metrics.residual_frequency_hz),
    )
    if _has(tr, "current"):
        out["current_residual_amplitude"] = float(np.ptp(tr["current"][w]) / 2)
        out["current_spectral_peak"] = spectral_peak(v, "current", v.metrics.current_residual_frequency_hz)
    if reference is not None:
        rt = reference.trajectory
        d_theta = tr["theta"] - np.interp(tr.t, rt.t, rt["theta"])
        d_rate = tr["theta_dot"] - np.interp(tr.t, rt.t, rt["theta_dot"])
        out.update(max_abs_theta_minus_rigid=float(np.max(np.abs(d_theta))),
                   max_theta_dot_minus_rigid=float(np.max(d_rate)),
                   min_theta_dot_minus_rigid=float(np.min(d_rate)))
    return out


def write_json(name: str, data: dict) -> Path:
    """Write ``data`` as ``docs/figures/reproduction/<name>.json`` (numpy scalars converted)."""
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}.json"
    write_summary(path, data)
    return path


def save(fig, name: str) -> Path:
    """Save a figure as ``docs/figures/reproduction/<name>.png`` at the scripts' dpi (no metadata)."""
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return path


def panels(n: int, title: str, width: float = 7.5, height: float = 2.1):
    """A column of ``n`` axes sharing the time axis, with a figure title."""
    fig, axes = plt.subplots(n, 1, figsize=(width, height * n + 0.4), sharex=True, squeeze=False)
    axes = axes[:, 0]
    fig.suptitle(title, fontsize=10)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    axes[-1].set_xlabel("t [s]")
    return fig, axes


def plot_signal(ax, t, y, name: str, **style):
    """One time series with the axis labelled by the signal's name and unit."""
    ax.plot(t, y, **style)
    ax.set_ylabel(f"{LABELS.get(name, name)} [{UNITS.get(name, '-')}]", fontsize=8)


def plot_runs(axes, names, runs: dict, styles: dict, T: float, theta_T: float | None = None):
    """Signals ``names`` (one per axis) of every labelled run that has them; T marked, target angle drawn."""
    for ax, name in zip(axes, names):
        for label, v in runs.items():
            if _has(v.trajectory, name):
                plot_signal(ax, v.trajectory.t, v.trajectory[name], name, label=label, **styles.get(label, {}))
        if name == "theta" and theta_T is not None:
            ax.axhline(theta_T, color="k", lw=0.6, ls=(0, (1, 3)))
        ax.axvline(T, color="k", lw=0.6, ls=":")
    axes[0].legend(fontsize=7, loc="best")


def plot_input(ax, signal, T: float, name: str, **style):
    """The sampled drive (jumps kept) and its zero value after the slew, up to 2T."""
    t = np.r_[signal.t, 2 * T]
    y = np.r_[signal.values[:, 0], signal.values[-1, 0]]
    plot_signal(ax, t, y, name, **style)
    ax.axvline(T, color="k", lw=0.6, ls=":")


def plot_spectra(axes, names, runs: dict, styles: dict, f_max: float | None = None):
    """Amplitude spectra over [T, 2T] (ocp.spectra.spectrum) of ``names`` per run, the dominant residual
    frequency of each run marked by a vertical line and written in the legend."""
    keys = {"tip_deflection": "residual_frequency_hz", "current": "current_residual_frequency_hz"}
    top = 0.0
    for ax, name in zip(axes, names):
        for label, v in runs.items():
            f_dom = getattr(v.metrics, keys[name])
            if f_dom is None or not _has(v.trajectory, name):
                continue
            w = _window(v.trajectory, v.T)
            f, amp = spectrum(v.trajectory.t[w], v.trajectory[name][w])
            line, = ax.plot(f, amp, label=f"{label}: {f_dom:.3f} Hz", **styles.get(label, {}))
            ax.axvline(f_dom, color=line.get_color(), lw=0.8, ls="--")
            top = max(top, f_dom)
        ax.set_ylabel(f"|{LABELS[name]}| [{UNITS[name]}]", fontsize=8)
        ax.set_title(f"spectrum of the {LABELS[name]} over [T, 2T]", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
        ax.legend(fontsize=7)
    for ax in axes:
        ax.set_xlim(0, f_max if f_max else 1.6 * top)
    axes[-1].set_xlabel("f [Hz]", fontsize=8)


def fmt(x, digits: int = 4) -> str:
    """A number for the printed summary ('-' for None)."""
    return "-" if x is None else f"{x:.{digits}g}"
