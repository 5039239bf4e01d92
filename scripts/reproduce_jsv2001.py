"""Reproduce the JSV 2001 paper (Al-Bedoor & Hamdan): a pi/6 slew in 2 s of a 1 m and a 3 m arm (spec §10.1).

For each arm (presets ``jsv-1m``, ``jsv-3m``) the cycloidal rigid inverse-dynamics torque (``ocp.inverse``) drives
four models over [0, 2T]: the rigid arm, the linear arm with the rigid/flexible inertia coupling ignored
(prescribed hub), the coupled linear arm (LIN) and the coupled nonlinear arm (NL4). One assumed mode reproduces
the paper; three modes show what the paper's truncation changes.

Writes ``docs/figures/reproduction/jsv_*.png`` and ``jsv2001.json`` and prints a summary. Run from the repo root:
``python scripts/reproduce_jsv2001.py``.
"""

from __future__ import annotations

import math
import time

import numpy as np

import _repro_common as rc
from model.scene import load_scene
from ocp.inverse import rigid_design
from ocp.profiles import make_profile
from ocp.spectra import dominant_frequency, zero_crossing_frequency
from ocp.verify import verify

THETA_T, T = math.pi / 6, 2.0
ARMS = ("jsv-1m", "jsv-3m")
MODES = (1, 3)
MODELS = {   # label -> fidelity changes (spec §4; A8, A9)
    "rigid": {"rigid": True},
    "linear, coupling ignored": {"shortening": "none", "coupling": False},
    "linear": {"shortening": "none"},
    "nonlinear": {"shortening": "quartic"},
}
LONG = ("jsv-3m", 1, 10)   # arm, modes, horizon in slew times: does the end position drift (paper, 3 m)?
STYLES = {"rigid": {"color": "k", "ls": "--", "lw": 1.0},
          "linear, coupling ignored": {"color": "tab:green", "ls": ":", "lw": 1.4},
          "linear": {"color": "tab:blue", "ls": "-.", "lw": 1.1},
          "nonlinear": {"color": "tab:red", "ls": "-", "lw": 0.9}}


def simulate_arm(preset: str, modes: int):
    """The design and the four model runs of one arm at ``modes`` assumed modes."""
    scene = load_scene(preset).with_model(modes=modes, coupling=True, rigid=False)
    design = rigid_design(scene, make_profile("cycloidal", THETA_T, T))
    runs = {label: rc.run(scene.with_model(**changes), design.signal, T, THETA_T)
            for label, changes in MODELS.items()}
    return scene, design, runs


def figures(tag: str, design, by_modes: dict) -> list:
    """Torque profile, responses (paper's N = 1), deviations from the rigid model, and N = 1 vs N = 3."""
    runs = by_modes[1]
    paths = []
    fig, (ax,) = rc.panels(1, f"JSV 2001, {tag} arm: rigid inverse-dynamics torque (cycloidal, pi/6 in {T:g} s)",
                           height=2.6)
    rc.plot_input(ax, design.signal, T, "torque", color="k")
    paths.append(rc.save(fig, f"jsv_{tag}_torque"))

    fig, axes = rc.panels(3, f"JSV 2001, {tag} arm, 1 mode: hub angle, hub velocity, tip deflection")
    rc.plot_runs(axes, ("theta", "theta_dot", "tip_deflection"), runs, STYLES, T, THETA_T)
    paths.append(rc.save(fig, f"jsv_{tag}_response"))

    fig, axes = rc.panels(2, f"JSV 2001, {tag} arm, 1 mode: difference from the rigid model")
    rigid = runs["rigid"].trajectory
    for label, v in runs.items():
        if label == "rigid":
            continue
        tr = v.trajectory
        rc.plot_signal(axes[0], tr.t, tr["theta"] - rigid["theta"], "theta", label=label, **STYLES[label])
        rc.plot_signal(axes[1], tr.t, tr["theta_dot"] - rigid["theta_dot"], "theta_dot", **STYLES[label])
    axes[0].set_ylabel("theta - theta_rigid [rad]", fontsize=8)
    axes[1].set_ylabel("theta_dot - theta_dot_rigid [rad/s]", fontsize=8)
    for ax in axes:
        ax.axvline(T, color="k", lw=0.6, ls=":")
    axes[0].legend(fontsize=7)
    paths.append(rc.save(fig, f"jsv_{tag}_deviation"))

    fig, axes = rc.panels(2, f"JSV 2001, {tag} arm: 1 mode (paper) vs 3 modes")
    for modes, style in ((1, {"lw": 1.2}), (3, {"lw": 0.8, "ls": "--"})):
        rigid = by_modes[modes]["rigid"].trajectory
        for label, color in (("linear", "tab:blue"), ("nonlinear", "tab:red")):
            tr = by_modes[modes][label].trajectory
            kw = dict(style, color=color, label=f"{label}, N = {modes}")
            rc.plot_signal(axes[0], tr.t, tr["theta"] - rigid["theta"], "theta", **kw)
            rc.plot_signal(axes[1], tr.t, tr["tip_deflection"], "tip_deflection", **kw)
    axes[0].set_ylabel("theta - theta_rigid [rad]", fontsize=8)
    for ax in axes:
        ax.axvline(T, color="k", lw=0.6, ls=":")
    axes[0].legend(fontsize=7, ncol=2)
    paths.append(rc.save(fig, f"jsv_{tag}_modes"))
    return paths


def long_run(preset: str, modes: int, periods: int) -> tuple[dict, object]:
    """LIN and NL4 over [0, periods * T]: over [T, periods * T] the mean hub-angle error and the tip's FFT and
    zero-crossing frequencies; per window [kT, (k+1)T] the mean angle error and the tip's half peak-to-peak."""
    scene = load_scene(preset).with_model(modes=modes)
    design = rigid_design(scene, make_profile("cycloidal", THETA_T, T))
    out = {"modes": modes, "t_end": periods * T, "windows": [[k * T, (k + 1) * T] for k in range(1, periods)]}
    fig, axes = rc.panels(2, f"JSV 2001, {preset}, {modes} mode: after the slew, [{T:g}, {periods * T:g}] s")
    for label in ("linear", "nonlinear"):
        traj = verify(scene.with_model(**MODELS[label]), design.signal, T, THETA_T, t_end=periods * T,
                      **rc.SIM).trajectory
        rows = []
        for a, b in out["windows"]:
            w = (traj.t >= a) & (traj.t <= b)
            rows.append({"mean_angle_error": float(np.mean(traj["theta"][w]) - THETA_T),
                         "tip_amplitude": float(np.ptp(traj["tip_deflection"][w]) / 2)})
        w = traj.t >= T
        whole = {"window": [T, periods * T], "mean_angle_error": float(np.mean(traj["theta"][w]) - THETA_T),
                 "tip_frequency_hz": dominant_frequency(traj.t[w], traj["tip_deflection"][w]),
                 "tip_frequency_zc_hz": zero_crossing_frequency(traj.t[w], traj["tip_deflection"][w])}
        out[label] = {"whole": whole, "per_window": rows}
        rc.plot_signal(axes[0], traj.t[w], traj["theta"][w] - THETA_T, "theta", label=label, **STYLES[label])
        rc.plot_signal(axes[1], traj.t[w], traj["tip_deflection"][w], "tip_deflection", **STYLES[label])
    axes[0].set_ylabel("theta - theta_T [rad]", fontsize=8)
    axes[0].legend(fontsize=7)
    return out, rc.save(fig, f"jsv_{preset.split('-')[1]}_long")


def main() -> None:
    start = time.perf_counter()
    data = {"paper": "JSV 2001 (Al-Bedoor & Hamdan)", "profile": "cycloidal", "theta_T": THETA_T, "T": T,
            "window": [T, 2 * T], "simulation": rc.SIM, "arms": {}}
    for preset in ARMS:
        tag = preset.split("-")[1]
        by_modes, entry = {}, {}
        for modes in MODES:
            scene, design, runs = simulate_arm(preset, modes)
            by_modes[modes] = runs
            entry.setdefault("inertia_total", scene.inertia_total)
            entry.setdefault("peak_torque", design.peak_torque)
            entry[f"modes_{modes}"] = {
                "frequencies": rc.first_frequencies(scene),
                "runs": {label: rc.record(v, None if label == "rigid" else runs["rigid"])
                         for label, v in runs.items()}}
        entry["figures"] = [p.name for p in figures(tag, design, by_modes)]
        data["arms"][preset] = entry
    preset, modes, periods = LONG
    data["arms"][preset]["long_run"], path = long_run(preset, modes, periods)
    data["arms"][preset]["figures"].append(path.name)
    path = rc.write_json("jsv2001", data)
    print_summary(data)
    print(f"wrote {path} and {sum(len(a['figures']) for a in data['arms'].values())} figures "
          f"in {time.perf_counter() - start:.1f} s")


def print_summary(data: dict) -> None:
    cols = {"final_angle_error": "angle err 2T", "max_abs_theta_minus_rigid": "max|th-rigid|",
            "max_theta_dot": "max th_dot", "peak_tip_deflection": "peak tip", "residual_amplitude": "resid tip",
            "residual_frequency_hz": "f FFT", "residual_frequency_zc_hz": "f zero-cross"}
    for preset, entry in data["arms"].items():
        print(f"{preset}: J_tot = {entry['inertia_total']:.5g} kg m^2, peak torque = {entry['peak_torque']:.5g} N m")
        for modes in MODES:
            block = entry[f"modes_{modes}"]
            fr = block["frequencies"]
            print(f"  N = {modes}: f1 hub-locked {fr['hub_locked_f1_hz']:.4f} Hz, coupled {fr['coupled_f1_hz']:.4f} Hz")
            print("    " + f"{'model':<26}" + "".join(f"{h:>14}" for h in cols.values()))
            for label, r in block["runs"].items():
                print("    " + f"{label:<26}" + "".join(f"{rc.fmt(r.get(c)):>14}" for c in cols))
        if "long_run" in entry:
            lr = entry["long_run"]
            for label in ("linear", "nonlinear"):
                w = lr[label]["whole"]
                print(f"  {label} over {w['window']} s: tip frequency {w['tip_frequency_hz']:.5f} Hz (FFT), "
                      f"{w['tip_frequency_zc_hz']:.5f} Hz (zero crossings), mean angle error "
                      f"{w['mean_angle_error']:.3g} rad")


if __name__ == "__main__":
    main()
