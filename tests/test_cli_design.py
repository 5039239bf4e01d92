"""The ``flexarm design`` command: refusal of infeasible limits, and the output folder of a feasible run."""

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from ocp.cli import main

KEYS = ("peak_voltage", "peak_current", "peak_torque", "final_angle_error", "peak_tip_deflection",
        "residual_amplitude", "residual_frequency_hz", "current_residual_frequency_hz", "rigid_final_angle_error",
        "theta_rest", "profile", "angle_deg", "time")


def test_infeasible_current_limit_exits_2_with_one_line_naming_the_shortest_time(tmp_path):
    """pi/4 in 2 s on em-Ke0.2 needs 11.6 A (rigid cycloidal design); 2.2 s would need 9.6 A."""
    out = tmp_path / "tmp"
    run = subprocess.run([sys.executable, "-m", "ocp.cli", "design", "em-Ke0.2", "--angle-deg", "45", "--time", "2",
                          "--imax", "10", "--out", str(out)], capture_output=True, text=True)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr
    assert "11.6 A > imax 10 A" in lines[0]
    T_min = float(lines[0].split("shortest feasible time for this profile is ")[1].split(" s")[0])
    assert 2.0 < T_min < 2.2
    assert not out.exists()


def test_torque_drive_limits_vmax_bounds_the_torque_and_imax_is_refused(tmp_path, capsys):
    """The rule of ``slew`` too: on a torque drive --vmax is the hub torque bound [N m], --imax has no meaning.
    jsv-1m (B = 0): the cycloidal peak torque of pi/4 in 2 s is J 2 pi theta_T / T^2 = 4.07 N m, so 1 mN m needs
    T = 2 s sqrt(4.07 / 1e-3) = 127.7 s (rounded up to 4 digits by the message)."""
    out = tmp_path / "x"
    assert main(["design", "jsv-1m", "--time", "2", "--imax", "10", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("flexarm: error: --imax = 10: has no meaning for a torque drive (scene jsv-1m: no motor circuit "
                   "in its model; --vmax bounds the hub torque [N m])")
    assert main(["design", "jsv-1m", "--time", "2", "--vmax", "0.001", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs 4.07 N m > vmax 0.001 N m" in err[0]
    assert "shortest feasible time for this profile is 127.7 s" in err[0]
    assert not out.exists()


def test_feasible_design_writes_input_trajectories_figures_and_summary(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["design", "em-Ke0.2", "--angle-deg", "45", "--time", "4", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in KEYS:
        assert key in summary, key
    assert summary["profile"] == "cycloidal" and summary["angle_deg"] == 45 and summary["time"] == 4
    assert summary["peak_current"] < 10 and summary["peak_voltage"] < 24      # the scene's limits
    assert summary["residual_amplitude"] > 1e-4 and summary["residual_frequency_hz"] > 1
    assert abs(summary["current_residual_frequency_hz"] - summary["residual_frequency_hz"]) < 1 / 4
    assert abs(summary["rigid_final_angle_error"]) < 1e-5 and summary["rigid"]["residual_amplitude"] == 0

    with open(out / "input.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "voltage"]
    data = np.array(rows[1:], dtype=float)
    assert data[0, 0] == 0 and np.max(np.diff(data[:, 0])) <= 1e-3 + 1e-12
    assert data[-1, 0] == data[-2, 0] == 4.0 and data[-1, 1] == 0.0 and data[-2, 1] > 0   # the jump at T

    for name in ("trajectory.csv", "trajectory_rigid.csv"):
        header = (out / name).read_text().splitlines()[0].split(",")
        assert header[:3] == ["t", "theta", "theta_dot"]
    for fig in ("input", "theta", "theta_dot", "tip_deflection", "current", "spectrum_tip_deflection",
                "spectrum_current"):
        assert (out / f"{fig}.png").stat().st_size > 0
    printed = capsys.readouterr().out
    assert "residual_frequency_hz" in printed and "rigid" in printed


def test_torque_drive_design_writes_a_torque_column(tmp_path):
    angle = 30.0
    out = tmp_path / "jsv"
    assert main(["design", "jsv-1m", "--angle-deg", str(angle), "--time", "2", "--out", str(out)]) == 0
    assert (out / "input.csv").read_text().splitlines()[0] == "t,torque"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["peak_current"] is None and summary["theta_rest"] is None
    assert summary["peak_torque"] == pytest.approx(
        summary["inertia_total"] * 2 * math.pi * math.radians(angle) / 4, rel=1e-10)
