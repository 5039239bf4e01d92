"""Reproduce the electromechanical paper: a DC-motor-driven flexible arm slewed pi/4 in 4 s (spec §10.2).

For each case (presets below) the cycloidal rigid inverse-dynamics voltage (``ocp.inverse``) drives the rigid
arm and the nonlinear (NL4) coupled arm with 1 assumed mode (the paper) and 3 modes, over [0, 2T]. Reported per
run: the spec §10.3 metrics (``ocp.verify``), the spectra of the tip deflection and of the armature current over
[T, 2T] with the dominant residual frequency, and the hub-locked and coupled first natural frequencies
(``model.analysis``).

The paper's K_e = 0.2 frequency "below 1 Hz" is examined with a variant of ``em-Ke0.2`` whose hub inertia is
the heavy-hub reading of the paper's Appendix A beta_1 (``hub.extra_inertia = m_H l^2``, spec §10.2, A4):
once with its own (consistent) rigid design, once driven by the disk-hub design voltage.

Writes ``docs/figures/reproduction/em_*.png`` and ``electromechanical.json`` and prints a summary. Run from the
repo root: ``python scripts/reproduce_electromechanical.py``.
"""

from __future__ import annotations

import math
import time

import _repro_common as rc
from model.scene import load_scene
from ocp.inverse import rigid_design
from ocp.profiles import make_profile
from ocp.spectra import dominant_frequency

THETA_T, T = math.pi / 4, 4.0
MODES = (1, 3)
CASES = {   # preset -> what it reproduces (spec §10.2, A10)
    "em-cantilever": "Figs. 7-8: clamped root (K_e = inf), eta = 0",
    "em-cantilever-eta45": "Figs. 9-10 as the text reads them: K_e = inf, eta = 45 deg",
    "em-Ke100-eta45": "Figs. 9-10 as the caption reads them: K_e = 100, eta = 45 deg",
    "em-Ke0.2": "Figs. 11-12: K_e = 0.2, eta = 0",
    "em-Ke0.2-eta45": "Figs. 11-12: K_e = 0.2, eta = 45 deg",
    "em-payload": "ours: clamped root, tip payload M = 0.135 kg, J_M = 5e-4 kg m^2 (the paper simulates none)",
}
PAIRS = {   # the paper's overlay figures: name -> presets compared
    "fig9_10": ("em-cantilever", "em-cantilever-eta45", "em-Ke100-eta45"),
    "fig11_12": ("em-Ke0.2", "em-Ke0.2-eta45"),
}
HEAVY = "em-Ke0.2"
RUN_STYLES = {"rigid": {"color": "k", "ls": "--", "lw": 1.0},
              "N = 1": {"color": "tab:red", "lw": 1.0},
              "N = 3": {"color": "tab:blue", "lw": 0.8, "ls": "-."}}
CASE_STYLES = [{"color": "tab:red", "lw": 1.0}, {"color": "tab:blue", "lw": 0.9, "ls": "--"},
               {"color": "tab:green", "lw": 0.9, "ls": ":"}]
RESPONSE = ("theta", "theta_dot", "tip_deflection", "current")
SPECTRA = ("tip_deflection", "current")
ZOOM_LABELS = {"tip_deflection": "tip", "current": "current"}


def heavy_hub(scene):
    """The heavy-hub reading of Appendix A beta_1: hub inertia m_H l^2 added as extra rotor inertia."""
    return scene.replace("hub.extra_inertia", scene.hub.mass * scene.arm.length**2)


def simulate_case(scene):
    """Rigid design of the slew on ``scene`` and its runs: rigid, NL4 with 1 and 3 modes."""
    design = rigid_design(scene, make_profile("cycloidal", THETA_T, T))
    runs = {"rigid": rc.run(scene.with_model(rigid=True), design.signal, T, THETA_T)}
    for modes in MODES:
        runs[f"N = {modes}"] = rc.run(scene.with_model(modes=modes), design.signal, T, THETA_T)
    return design, runs


def case_entry(scene, design, runs, about: str) -> dict:
    """The JSON numbers of one case: design peaks, frequencies and run records per number of modes."""
    entry = {"about": about, "inertia_total": scene.inertia_total, "hub_inertia": scene.hub.inertia,
             "K_e": scene.root.K_e, "attachment_deg": scene.root.attachment_deg,
             "design": {"peak_voltage": design.peak_voltage, "peak_current": design.peak_current,
                        "peak_torque": design.peak_torque},
             "rigid": rc.record(runs["rigid"])}
    fft_resolution = 1.0 / T   # the residual window [T, 2T] is T long
    for modes in MODES:
        r = rc.record(runs[f"N = {modes}"], runs["rigid"])
        f_tip, f_cur = r["residual_frequency_hz"], r["current_residual_frequency_hz"]
        r["theta_rest_error"] = r["theta_rest"] - THETA_T   # spec §9 property 2: 0 for every model
        tr = runs[f"N = {modes}"].trajectory                 # a spectrum over the whole run [0, 2T] instead
        r["whole_run_tip_frequency_hz"] = dominant_frequency(tr.t, tr["tip_deflection"])
        r["whole_run_current_frequency_hz"] = dominant_frequency(tr.t, tr["current"])
        r["fft_resolution_hz"] = fft_resolution
        r["current_matches_tip"] = (f_tip is not None and f_cur is not None
                                    and abs(f_tip - f_cur) < fft_resolution)
        entry[f"modes_{modes}"] = {"frequencies": rc.first_frequencies(scene.with_model(modes=modes)), "run": r}
    return entry


def case_figures(tag: str, design, runs: dict, title: str) -> list:
    """Response (voltage, angle, velocity, tip, current; tip and current zoomed on [T, 2T]) and the spectra."""
    fig, axes = rc.panels(7, f"{tag}: {title}", height=1.45)
    rc.plot_input(axes[0], design.signal, T, "voltage", color="k")
    rc.plot_runs(axes[1:5], RESPONSE, runs, RUN_STYLES, T, THETA_T)
    for ax, name in zip(axes[5:], ("tip_deflection", "current")):
        for label in ("N = 1", "N = 3"):
            tr = runs[label].trajectory
            w = tr.t >= T
            rc.plot_signal(ax, tr.t[w], tr[name][w], name, **RUN_STYLES[label])
        ax.set_ylabel(f"{ZOOM_LABELS[name]} on [T, 2T] [{rc.UNITS[name]}]", fontsize=8)
    paths = [rc.save(fig, f"em_{tag}_response")]
    fig, axes = rc.panels(2, f"{tag}: residual spectra (dominant frequency marked)", height=2.3)
    rc.plot_spectra(axes, SPECTRA, {k: v for k, v in runs.items() if k != "rigid"}, RUN_STYLES)
    paths.append(rc.save(fig, f"em_{tag}_spectra"))
    return paths


def pair_figures(name: str, presets, results: dict) -> list:
    """The paper's overlays (one mode): responses and spectra of several cases in one figure each."""
    runs = {p: results[p][1]["N = 1"] for p in presets}
    styles = dict(zip(presets, CASE_STYLES))
    fig, axes = rc.panels(4, f"{name.replace('_', '-')}: " + " vs ".join(presets) + " (1 mode)", height=1.9)
    rc.plot_runs(axes, RESPONSE, runs, styles, T, THETA_T)
    paths = [rc.save(fig, f"em_{name}_response")]
    fig, axes = rc.panels(2, f"{name.replace('_', '-')}: residual spectra (1 mode)", height=2.3)
    rc.plot_spectra(axes, SPECTRA, runs, styles)
    paths.append(rc.save(fig, f"em_{name}_spectra"))
    return paths


def voltage_figure(results: dict) -> object:
    """Fig. 6: the design voltages (they differ only through J_tot: eta and the payload)."""
    fig, (ax,) = rc.panels(1, f"rigid inverse-dynamics voltage, cycloidal pi/4 in {T:g} s (Fig. 6)", height=2.8)
    seen = {}
    for preset, (design, _) in results.items():
        seen.setdefault(round(design.peak_voltage, 9), (preset, design))
    for style, (preset, design) in zip(CASE_STYLES, seen.values()):
        rc.plot_input(ax, design.signal, T, "voltage", label=f"{preset} (J = {design.inertia_total:.4g} kg m^2)",
                      **style)
    ax.legend(fontsize=7)
    return rc.save(fig, "em_fig6_voltage")


def heavy_hub_study(results: dict) -> tuple[dict, list]:
    """em-Ke0.2 with hub inertia m_H l^2: redesigned for it, and driven by the disk-hub voltage."""
    base = load_scene(HEAVY)
    scene = heavy_hub(base)
    design, runs = simulate_case(scene)
    entry = case_entry(scene, design, runs, "em-Ke0.2 with hub.extra_inertia = m_H l^2, its own rigid design")
    disk_design = results[HEAVY][0]
    mismatch = {"rigid": rc.run(scene.with_model(rigid=True), disk_design.signal, T, THETA_T),
                "N = 1": rc.run(scene.with_model(modes=1), disk_design.signal, T, THETA_T)}
    entry["disk_design_voltage"] = {"about": "the disk-hub (em-Ke0.2) design voltage applied to the heavy hub",
                                    "rigid": rc.record(mismatch["rigid"]),
                                    "N = 1": rc.record(mismatch["N = 1"], mismatch["rigid"])}
    paths = case_figures("Ke0.2-heavyhub", design, runs, "hub inertia m_H l^2 (Appendix A reading), own design")
    fig, axes = rc.panels(4, "em-Ke0.2 heavy hub driven by the disk-hub design voltage (1 mode)", height=1.9)
    rc.plot_runs(axes, RESPONSE, mismatch, RUN_STYLES, T, THETA_T)
    paths.append(rc.save(fig, "em_Ke0.2-heavyhub_disk-voltage_response"))
    return entry, paths


def main() -> None:
    start = time.perf_counter()
    results = {preset: simulate_case(load_scene(preset)) for preset in CASES}
    data = {"paper": "electromechanical (flexible arm, flexible root, DC motor)", "profile": "cycloidal",
            "theta_T": THETA_T, "T": T, "window": [T, 2 * T], "simulation": rc.SIM, "cases": {}}
    figures = []
    for preset, (design, runs) in results.items():
        scene = load_scene(preset)
        data["cases"][preset] = case_entry(scene, design, runs, CASES[preset])
        data["cases"][preset]["heavy_hub_coupled_f1_hz"] = {
            str(m): rc.first_frequencies(heavy_hub(scene).with_model(modes=m))["coupled_f1_hz"] for m in MODES}
        figures += case_figures(preset.removeprefix("em-"), design, runs, CASES[preset])
    figures.append(voltage_figure(results))
    for name, presets in PAIRS.items():
        figures += pair_figures(name, presets, results)
    data["heavy_hub"], paths = heavy_hub_study(results)
    figures += paths
    data["figures"] = [p.name for p in figures]
    path = rc.write_json("electromechanical", data)
    print_summary(data)
    print(f"wrote {path} and {len(figures)} figures in {time.perf_counter() - start:.1f} s")


def print_summary(data: dict) -> None:
    cols = ("hub_locked_f1_hz", "coupled_f1_hz", "residual_frequency_hz", "current_residual_frequency_hz",
            "peak_tip_deflection", "residual_amplitude", "current_residual_amplitude", "final_angle_error")
    heads = ("f1 locked", "f1 coupled", "f tip", "f current", "peak tip", "resid tip", "resid i", "angle err")
    print(f"{'case':<22}{'N':>2}{'V peak':>8}{'I peak':>8}" + "".join(f"{h:>11}" for h in heads))
    entries = dict(data["cases"], **{"Ke0.2 heavy hub": data["heavy_hub"]})
    for name, e in entries.items():
        for modes in MODES:
            block = e[f"modes_{modes}"]
            row = dict(block["frequencies"], **block["run"])
            print(f"{name:<22}{modes:>2}{e['design']['peak_voltage']:>8.3f}{e['design']['peak_current']:>8.3f}"
                  + "".join(f"{rc.fmt(row[c]):>11}" for c in cols))
    bad = [n for n, e in entries.items() for m in MODES if not e[f"modes_{m}"]["run"]["current_matches_tip"]]
    print("current and tip residual frequencies agree within 1/T = "
          f"{1 / T:g} Hz in every run" if not bad else f"current/tip frequency MISMATCH in {bad}")


if __name__ == "__main__":
    main()
