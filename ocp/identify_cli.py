"""``flexarm identify SCENE --data FILE.csv --fit FIELD[=LO:HI][,FIELD...] [--out DIR]``: the command and its
output folder (identified.toml, summary.json, fit.png). The fitting itself is ``ocp.identify``."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from model.scene import load_scene, scene_to_toml  # noqa: E402
from ocp.identify import DEFAULT_FIT_MODES, Identification, identify  # noqa: E402
from ocp.identify_fields import FITTABLE  # noqa: E402
from ocp.measurements import Measurements  # noqa: E402
from ocp.report import UNITS, write_summary  # noqa: E402


def add_identify_parser(subparsers) -> None:
    """Register the ``identify`` command on an argparse subparsers object."""
    p = subparsers.add_parser("identify", help="fit scene parameters to measured data (least squares over the "
                                               "trajectory) and write the identified scene")
    p.add_argument("scene", help="the initial guess: preset name or scene file")
    p.add_argument("--data", required=True, help="CSV with a header row: t, the drive (voltage or torque) and any "
                                                 "of theta, theta_dot, current, tip_deflection (SI units)")
    p.add_argument("--fit", required=True, help="fields to fit, with optional bounds, e.g. arm.EI,root.K_e=0.05:0.5 "
                                                f"(fittable: {', '.join(FITTABLE)})")
    p.add_argument("--modes", type=int, default=DEFAULT_FIT_MODES,
                   help=f"assumed modes of the fitted model (default {DEFAULT_FIT_MODES}, at most the scene's)")
    p.add_argument("--out", default="flexarm-out/identify", help="output folder (default flexarm-out/identify)")
    p.set_defaults(func=_cmd_identify)


def _cmd_identify(args) -> int:
    scene = load_scene(args.scene)
    data = Measurements.from_csv(args.data, scene.drive.kind)
    result = identify(scene, data, args.fit, modes=args.modes)
    out = write_identification(args.out, result, data)
    for f, v, s in zip(result.fields, result.value, result.std):
        print(f"  {f.name:<18} {f.initial:>12.6g} -> {v:>12.6g} +- {s:.3g} (std)"
              + ("" if result.identifiable[f.name] else "   NOT IDENTIFIABLE"))
    if result.f1_hz is not None:
        print(f"  f1 = {result.f1_hz:.5g} Hz +- {result.f1_std_hz or float('nan'):.2g}"
              + (f"; from the current spectrum {result.f1_from_current_hz:.5g} Hz"
                 if result.f1_from_current_hz else ""))
    print(f"  status: {result.status}; {result.iterations} iterations, {result.simulations} simulations, "
          f"{result.wall_time_s:.1f} s")
    if result.robust_band:
        print(f"  robust band: {result.robust_band}")
    print(f"wrote {out}/identified.toml, summary.json, fit.png")
    return 0 if result.status == "ok" else 1


def write_identification(out_dir: str | Path, result: Identification, data: Measurements) -> Path:
    """Write identified.toml, summary.json and fit.png of ``result`` into ``out_dir``; returns the folder."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "identified.toml").write_text(scene_to_toml(result.scene))
    write_summary(out / "summary.json", result.to_dict())
    plot_fit(out / "fit.png", result, data)
    return out


def plot_fit(path: Path, result: Identification, data: Measurements) -> Path:
    """Per measured column: measured against re-simulated (top) and the residual (bottom), against t [s]."""
    m = len(data.columns)
    fig, axes = plt.subplots(2, m, figsize=(6 * m, 5.5), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": (2, 1)})
    for j, name in enumerate(data.columns):
        unit = UNITS.get(name, "-")
        sim = result.trajectory[name]
        top, bottom = axes[0, j], axes[1, j]
        top.plot(data.t, data[name], lw=0.6, label="measured")
        top.plot(data.t, sim, lw=0.9, label=f"identified ({result.fit_modes} modes)")
        top.set(title=name, ylabel=f"{name} [{unit}]")
        top.legend()
        bottom.plot(data.t, data[name] - sim, lw=0.5, color="k")
        bottom.set(xlabel="t [s]", ylabel=f"residual [{unit}]",
                   title=f"rms {result.rms_residual[name]:.3g} {unit}")
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
    fig.suptitle(f"{result.scene.name}: {result.status}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
