"""The reports of verified runs: figures (matplotlib, Agg backend, PNG) and ``write_summary`` (summary.json). No
physics here.

``design_figures(out_dir, signal, runs, T)`` draws, for one or more labelled runs (``ocp.verify.Verification``)
of the same drive ``signal``: the input, hub angle, hub velocity, tip deflection, armature current, and the
amplitude spectra (``ocp.spectra.spectrum``) of the tip deflection and of the current over the residual window
[T, 2T] with each run's dominant residual frequency marked. ``study_figures(folder, study, rows)`` draws a
parameter study's metrics (``ocp.study``, the rows of its results.csv) against its swept parameters.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from model.simulate import DriveSignal  # noqa: E402
from ocp.study import Study  # noqa: E402
from ocp.study_results import csv_value  # noqa: E402
from ocp.spectra import residual_envelope, spectrum  # noqa: E402

UNITS = {"theta": "rad", "theta_dot": "rad/s", "tip_deflection": "m", "current": "A", "voltage": "V",
         "torque": "N m", "theta_ddot": "rad/s^2"}


SINGLE_AXES_MARGINS = {"left": 0.16, "right": 0.97, "bottom": 0.13, "top": 0.91}
"""Margins of the single-axes figures (7 x 3.6 in, ``_axes``), as fractions of the figure. Fixed rather than
``tight_layout``, which measures every text in a dry draw: a third of such a figure's time, and the main job draws
~50. tests/test_report.py checks that every text of each such figure stays inside them, with the widest tick
labels it finds (a signal of -0.00025, a constant one, scales of 1e-9 and 1e5 with their offset texts)."""


def _save(fig, path: Path, tight: bool = True) -> Path:
    """Write ``fig`` as PNG and close it; ``tight``: lay it out first (figures without fixed margins)."""
    if tight:
        fig.tight_layout()
        fig.set_layout_engine(None)     # else savefig lays the figure out again in a dry draw: 94 -> 67 ms
    fig.savefig(path, dpi=120, pil_kwargs={"compress_level": 1})   # fastest zlib: 0.18 -> 0.15 s, 1.2x bytes
    plt.close(fig)
    return path


def _axes(title: str, xlabel: str, ylabel: str):
    """A single-axes figure with SINGLE_AXES_MARGINS (save it with ``_save(fig, path, tight=False)``)."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    fig.subplots_adjust(**SINGLE_AXES_MARGINS)
    ax.set(xlabel=xlabel, ylabel=ylabel)
    ax.set_title(title, y=1.0)      # a fixed place: else every draw measures the axes for it (a fifth of the time)
    ax.grid(True, alpha=0.3)
    return fig, ax


def plot_signal(path: Path, signal: DriveSignal, T: float) -> Path:
    """The drive signal's samples (jumps drawn as vertical steps) and its held last value up to 2T, with the
    slew end T [s] marked."""
    fig, ax = _axes("drive input", "t [s]", ", ".join(f"{n} [{UNITS.get(n, '-')}]" for n in signal.names))
    t = np.r_[signal.t, max(2 * T, signal.t[-1])]
    for j, name in enumerate(signal.names):
        ax.plot(t, np.r_[signal.values[:, j], signal.values[-1, j]], label=name)
    ax.axvline(T, color="k", lw=0.8, ls=":")
    ax.legend()
    return _save(fig, path, tight=False)


def plot_runs(path: Path, name: str, runs: dict, T: float, reference: float | None = None) -> Path | None:
    """Signal ``name`` of every run that has it against time; ``reference`` draws a horizontal line (e.g.
    the target angle). None (no file) when no run has the signal."""
    have = {label: v.trajectory for label, v in runs.items() if _has(v.trajectory, name)}
    if not have:
        return None
    fig, ax = _axes(name, "t [s]", f"{name} [{UNITS.get(name, '-')}]")
    for label, traj in have.items():
        ax.plot(traj.t, traj[name], label=label)
    if reference is not None:
        ax.axhline(reference, color="k", lw=0.8, ls="--", label="target")
    ax.axvline(T, color="k", lw=0.8, ls=":")
    ax.legend()
    return _save(fig, path, tight=False)


def plot_spectrum(path: Path, name: str, runs: dict, T: float, marks: dict) -> Path | None:
    """Amplitude spectrum of ``name`` over [T, 2T] per run; ``marks`` maps run label -> frequency [Hz] (or
    None) drawn as a dashed line. None when no run has a residual of that signal."""
    have = {label: v.trajectory for label, v in runs.items() if _has(v.trajectory, name) and marks.get(label)}
    if not have:
        return None
    fig, ax = _axes(f"spectrum of {name} over [T, 2T]", "f [Hz]", f"|{name}| [{UNITS.get(name, '-')}]")
    f_top = 0.0
    for label, traj in have.items():
        window = (traj.t >= T) & (traj.t <= 2 * T)
        f, amp = spectrum(traj.t[window], traj[name][window])
        line, = ax.plot(f, amp, label=label)
        ax.axvline(marks[label], color=line.get_color(), ls="--", lw=0.9, label=f"{label}: {marks[label]:.3f} Hz")
        f_top = max(f_top, marks[label])
    ax.set_xlim(0, 3 * f_top)
    ax.legend()
    return _save(fig, path, tight=False)


def _has(traj, name: str) -> bool:
    return name in traj.state_names + traj.output_names + traj.input_names


def design_figures(out_dir: str | Path, signal: DriveSignal, runs: dict, T: float, theta_T: float) -> list[Path]:
    """Write the design figures into ``out_dir``; ``runs`` maps a label to a Verification. Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [plot_signal(out / "input.png", signal, T),
             plot_runs(out / "theta.png", "theta", runs, T, reference=theta_T),
             plot_runs(out / "theta_dot.png", "theta_dot", runs, T),
             plot_runs(out / "tip_deflection.png", "tip_deflection", runs, T),
             plot_runs(out / "current.png", "current", runs, T),
             plot_spectrum(out / "spectrum_tip_deflection.png", "tip_deflection", runs, T,
                           {k: v.metrics.residual_frequency_hz for k, v in runs.items()}),
             plot_spectrum(out / "spectrum_current.png", "current", runs, T,
                           {k: v.metrics.current_residual_frequency_hz for k, v in runs.items()})]
    return [p for p in paths if p is not None]


def plot_insensitivity(path: Path, curve) -> Path:
    """Residual amplitude [m] (log) against the uncertain field's factor for every design of ``curve``
    (``ocp.bands.Insensitivity``), with the level line (5 % of the yardstick) and the nominal marked."""
    fig, ax = _axes(f"insensitivity to {curve.field}", f"{curve.field} / nominal", "residual amplitude [m]")
    for name, r in curve.residual.items():
        ax.semilogy(curve.factors, np.maximum(r, 1e-300), "-" if name == "optimal" else "--", lw=2 if name ==
                    "optimal" else 1, label=f"{name} (width {curve.width(name):.3g})")
    ax.axhline(curve.level, color="k", lw=0.8, ls=":", label=f"{100 * curve.level / curve.yardstick:g} % of the "
               f"rigid residual")
    ax.axvline(1.0, color="grey", lw=0.6)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path, tight=False)


def plot_comparison(path: Path, designs: dict, T: float, unit: str) -> Path:
    """One page for every design (``{name: (Verification on the scene)}``): tip deflection over [0, 2T], the
    residual window [T, 2T] as each design's ``residual_envelope`` on a log scale (the designs' residuals span
    decades: on a linear zoom the rigid one hid every other), the drive input and the armature current (when the
    drive has one)."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 7))
    (tip, zoom), (drive, current) = axes
    for name, v in designs.items():
        tr = v.trajectory
        style = dict(lw=2 if name == "optimal" else 0.9, label=name)
        tip.plot(tr.t, tr["tip_deflection"], **style)
        late = tr.t >= T
        envelope = residual_envelope(tr.t[late], tr["tip_deflection"][late], v.metrics.residual_frequency_hz)
        if np.any(envelope > 0):
            zoom.semilogy(tr.t[late], np.where(envelope > 0, envelope, np.nan), **style)
        if "voltage" in tr.input_names or "torque" in tr.input_names:
            drive.plot(tr.t, tr[tr.input_names[0]], **style)
        if _has(tr, "current"):
            current.plot(tr.t, tr["current"], **style)
    for ax, (title, ylabel) in zip(axes.ravel(), (("tip deflection", "m"),
                                                  ("residual window [T, 2T]: |tip deflection|, peak over a period", "m"),
                                                  ("drive input", unit), ("armature current", "A"))):
        ax.set(title=title, xlabel="t [s]", ylabel=ylabel)
        ax.grid(True, alpha=0.3)
        ax.axvline(T, color="k", lw=0.6, ls=":")
    tip.legend(fontsize=7, ncol=2)
    return _save(fig, path)



FIGURE_METRICS = ("residual_amplitude", "peak_current", "peak_voltage", "residual_frequency_hz", "current_peak_hz",
                  "solve_time_s")
_METRIC_UNITS = {"residual_amplitude": "m", "peak_current": "A", "peak_voltage": "V", "residual_frequency_hz": "Hz",
          "current_peak_hz": "Hz", "solve_time_s": "s"}


def _value(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _axis(study: Study, name: str, rows: list[dict]):
    """Positions and tick labels of a swept parameter: numeric, or categorical when a value is not finite."""
    labels = [r[name] for r in rows]
    nums = np.array([_value(t) for t in labels])
    if study.sweep_kind == "grid":
        order = [csv_value(v) if not isinstance(v, str) else v for v in dict(study.params)[name]]
        if not np.all(np.isfinite(nums)):
            pos = np.array([order.index(t) if t in order else math.nan for t in labels], float)
            return pos, order, True
    return nums, None, False


def study_figures(folder: str | Path, study: Study, rows: list[dict]) -> list[Path]:
    """The metrics against the swept parameters, one PNG a metric: lines (one a task) for a 1-D sweep, heat maps
    (one a task) for a 2-D grid, scatter plots against each parameter otherwise. Failed cases are left out."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r.get("status") == "ok"]
    names = study.param_names
    written = []
    if not ok:
        return written
    for metric in FIGURE_METRICS:
        tasks = [t for t in study.tasks if f"{t}.{metric}" in ok[0]
                 and np.any(np.isfinite([_value(r[f"{t}.{metric}"]) for r in ok]))]
        if not tasks:
            continue
        label = f"{metric} [{_METRIC_UNITS[metric]}]"
        if len(names) == 2 and study.sweep_kind == "grid":
            (xn, xv), (yn, yv) = study.params
            fig, axes = plt.subplots(1, len(tasks), figsize=(4.6 * len(tasks), 3.8), squeeze=False)
            xl = [v if isinstance(v, str) else csv_value(v) for v in xv]
            yl = [v if isinstance(v, str) else csv_value(v) for v in yv]
            for ax, task in zip(axes[0], tasks):
                grid = np.full((len(yl), len(xl)), math.nan)
                for r in ok:
                    if r[xn] in xl and r[yn] in yl:
                        grid[yl.index(r[yn]), xl.index(r[xn])] = _value(r[f"{task}.{metric}"])
                im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
                ax.set(xticks=range(len(xl)), xticklabels=xl, yticks=range(len(yl)), yticklabels=yl,
                       xlabel=xn, ylabel=yn, title=task)
                fig.colorbar(im, ax=ax, label=label)
        else:
            fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 3.6), squeeze=False)
            for ax, name in zip(axes[0], names):
                pos, ticks, categorical = _axis(study, name, ok)
                for task in tasks:
                    y = np.array([_value(r[f"{task}.{metric}"]) for r in ok])
                    order = np.argsort(pos, kind="stable")
                    if len(names) == 1:
                        ax.plot(pos[order], y[order], "o-", label=task)
                    else:
                        ax.plot(pos, y, "o", ms=3, alpha=0.7, label=task)
                if categorical:
                    ax.set(xticks=range(len(ticks)), xticklabels=ticks)
                ax.set(xlabel=name, ylabel=label)
                ax.grid(True, alpha=0.3)
                ax.legend(fontsize=8)
        fig.suptitle(f"{study.name}: {metric}")
        fig.tight_layout()
        path = folder / f"{metric}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def write_summary(path: str | Path, summary: dict) -> None:
    """Write a summary dict as pretty JSON (numpy scalars converted): the summary.json of every command."""
    Path(path).write_text(json.dumps(summary, indent=2, default=lambda o: o.item() if hasattr(o, "item") else str(o))
                          + "\n")
