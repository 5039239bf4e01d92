"""The single-axes figures have fixed margins (``ocp.report.SINGLE_AXES_MARGINS``, no tight_layout): every text
of each kind (title, axis labels, tick labels, offset text, legend) must stay inside the figure, for values whose
tick labels are as wide as the margins allow (-0.00025: 8 characters) and for small and large scales."""

from types import SimpleNamespace

import numpy as np
import pytest

from model.simulate import DriveSignal, Trajectory
from ocp import report
from ocp.spectra import residual_envelope

T = 2.0
SCALES = (2.5e-4, 3e-9, 1.2e5)
"""Amplitudes whose tick labels are the widest plain ones (-0.00025) or carry an offset text (1e-9, 1e5)."""


def _run(amplitude: float, f_hz: float) -> SimpleNamespace:
    """A Verification-like run: a trajectory of every plotted signal oscillating at f_hz with ``amplitude``."""
    t = np.linspace(0.0, 2 * T, 4001)
    wave = -amplitude * np.cos(2 * np.pi * f_hz * t)
    names = ("theta", "theta_dot", "current")
    traj = Trajectory(t=t, x=np.column_stack([wave] * 3), y=wave[:, None], u=wave[:, None], state_names=names,
                      output_names=("tip_deflection",), input_names=("voltage",), success=True, message="")
    return SimpleNamespace(trajectory=traj, metrics=SimpleNamespace(residual_frequency_hz=f_hz,
                                                                    current_residual_frequency_hz=f_hz))


def _drawn_inside(monkeypatch, tmp_path, draw) -> list[str]:
    """The figures ``draw`` saves whose texts reach outside the figure (names and overflow in inches)."""
    save, outside = report._save, []

    def checked(fig, path, tight=True):
        fig.canvas.draw()
        box = fig.get_tightbbox(fig.canvas.get_renderer())
        w, h = fig.get_size_inches()
        if box.x0 < 0 or box.y0 < 0 or box.x1 > w or box.y1 > h:
            outside.append(f"{path.name}: texts span {box.bounds} in a {w} x {h} in figure")
        return save(fig, path, tight)

    monkeypatch.setattr(report, "_save", checked)
    draw()
    return outside


@pytest.mark.parametrize("amplitude", SCALES)
def test_design_figures_keep_every_text_inside_their_fixed_margins(monkeypatch, tmp_path, amplitude):
    runs = {"a design with a long name": _run(amplitude, 16.0), "high_fidelity": _run(amplitude, 48.0)}
    signal = DriveSignal(np.linspace(0, T, 201), -amplitude * np.ones(201))
    paths = []
    outside = _drawn_inside(monkeypatch, tmp_path, lambda: paths.extend(
        report.design_figures(tmp_path, signal, runs, T, theta_T=amplitude)))
    assert len(paths) == 7 and not outside, outside


@pytest.mark.parametrize("amplitude", SCALES)
def test_the_insensitivity_figure_keeps_every_text_inside_its_fixed_margins(monkeypatch, tmp_path, amplitude):
    factors = np.linspace(0.64, 1.44, 41)
    residual = {name: amplitude * (1 + (factors - 1) ** 2 * k) for k, name in
                enumerate(("rigid", "zv", "zvd", "ei", "mzv", "ei2", "optimal"))}
    curve = SimpleNamespace(field="payload.inertia", factors=factors, residual=residual, level=0.05 * amplitude,
                            yardstick=amplitude, width=lambda name: 0.123)
    outside = _drawn_inside(monkeypatch, tmp_path, lambda: report.plot_insensitivity(tmp_path / "i.png", curve))
    assert not outside, outside


def test_the_residual_envelope_is_a_decaying_oscillation_s_amplitude():
    """``ocp.spectra.residual_envelope`` (``plot_comparison``'s residual panel) of A e^-t sin(2 pi f t) sampled at 1 ms: at each interior sample it lies between the
    amplitude half a period later and half a period earlier (the window is one period), less the 1 ms sampling's
    miss of the crest (cos(pi f dt) > 0.99 at 16 Hz); without a frequency it is |y|."""
    t = np.linspace(0.0, 1.0, 1001)
    f, half = 16.0, 0.5 / 16.0
    y = 1e-6 * np.exp(-t) * np.sin(2 * np.pi * f * t)
    envelope = residual_envelope(t, y, f)
    inner = (t > half) & (t < 1.0 - half)
    assert np.all(envelope >= np.abs(y))
    assert np.all(envelope[inner] <= 1e-6 * np.exp(-(t[inner] - half)) * (1 + 1e-12))
    assert np.all(envelope[inner] >= 0.99 * 1e-6 * np.exp(-(t[inner] + half)))
    assert np.array_equal(residual_envelope(t, y, None), np.abs(y))
