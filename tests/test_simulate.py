"""Simulation API (model/simulate.py): DriveSignal validation, holds and CSV round trip, the documented
signal semantics checked through exact rigid-body solutions, simulate() errors, and `flexarm simulate`."""
from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from model.dynamics import build_model
from model.errors import InputError, SimulationFailed
from model.scene import load_scene, scene_to_toml
from model.simulate import DriveSignal, simulate
from model.validity import VALIDITY_LIMITS
from ocp.inverse import rigid_design
from ocp.profiles import make_profile

TRAJ_COLUMNS = ["t", "theta", "theta_dot", "tip_deflection", "tip_shortening", "current", "voltage", "torque",
                "energy"]


def flexarm_cmd() -> list[str]:
    exe = shutil.which("flexarm")
    return [exe] if exe else [sys.executable, "-m", "ocp.cli"]


def rigid_torque_scene():
    """JSV hub + 1 m arm as a RIGID body under a torque, B = 0: θ̈ = T(t)/J_tot exactly."""
    s = load_scene("jsv-1m").with_model(rigid=True)
    assert s.motor.B == 0
    return s


# ----------------------------------------------------------------------------- DriveSignal validation

@pytest.mark.parametrize("t,values,kw,match", [
    ([], [], {}, "non-empty"),
    ([[0.0, 1.0]], [[1.0, 2.0]], {}, "1-D"),
    ([0.0, 1.0], [1.0, 2.0, 3.0], {}, "shape"),
    ([0.0, 1.0], [[1.0, 2.0], [3.0, 4.0]], {}, "shape"),             # 2 columns for a 1-name drive
    ([0.0, 1.0], [1.0, 2.0], {"names": ("theta", "theta_dot", "theta_ddot")}, "shape"),
    ([0.0, np.nan], [1.0, 2.0], {}, "finite"),
    ([0.0, 1.0], [1.0, np.inf], {}, "finite"),
    ([0.0, 2.0, 1.0], [1.0, 2.0, 3.0], {}, "non-decreasing"),
    ([0.0, 1.0, 1.0, 1.0], [1.0, 2.0, 3.0, 4.0], {}, "at most two"),
    ([0.0, 1.0], [1.0, 2.0], {"hold": "cubic"}, "hold"),
])
def test_drive_signal_validation(t, values, kw, match):
    with pytest.raises(InputError, match=match):
        DriveSignal(np.array(t, dtype=float), np.array(values, dtype=float), **kw)


def test_drive_signal_evaluation_semantics():
    """Linear: interpolation, right-continuous at a repeated time (jump), held after the last sample.
    ZOH: each value held from its sample to the next, held after the last sample."""
    lin = DriveSignal([0.0, 1.0, 1.0, 2.0], [0.0, 2.0, -1.0, 1.0])
    np.testing.assert_allclose(lin([0.5, 1.0, 1.5, 2.0, 5.0])[:, 0], [1.0, -1.0, 0.0, 1.0, 1.0], rtol=0, atol=1e-15)
    assert lin(np.nextafter(1.0, 0.0))[0, 0] == pytest.approx(2.0)
    np.testing.assert_array_equal(lin.breakpoints(), [1.0, 2.0])
    zoh = DriveSignal([0.0, 1.0, 2.0], [3.0, -1.0, 0.5], hold="zoh")
    np.testing.assert_array_equal(zoh([0.0, 0.999, 1.0, 1.5, 2.0, 7.0])[:, 0], [3.0, 3.0, -1.0, -1.0, 0.5, 0.5])
    np.testing.assert_array_equal(zoh.breakpoints(), [0.0, 1.0, 2.0])


def test_csv_files_hold_what_the_csv_module_writes(tmp_path):
    """The CSV writer formats rows with one %-string (3x faster than csv.writer); the bytes are csv.writer's with
    10 significant digits ("{:.10g}"), CRLF line ends included, for awkward values too (signed zero, subnormal,
    large, non-finite)."""
    import io
    from model.simulate import _write_csv
    values = np.array([[0.0, -0.0, 5e-324, 1e-300], [123456789012.0, -1.0 / 3.0, np.nan, -np.inf],
                       [2.5, 1e21, 1e-5, 7.0]])
    _write_csv(tmp_path / "a.csv", ("t", "x", "y", "z"), values)
    expected = io.StringIO(newline="")
    writer = csv.writer(expected)
    writer.writerow(["t", "x", "y", "z"])
    writer.writerows([[f"{v:.10g}" for v in row] for row in values])
    assert (tmp_path / "a.csv").read_bytes() == expected.getvalue().encode()


def test_drive_signal_csv_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0, 3, 40))
    values = rng.normal(size=(40, 3)) * [1.0, 10.0, 1e-3]
    sig = DriveSignal(t, values, hold="zoh", names=("theta", "theta_dot", "theta_ddot"))
    path = tmp_path / "angle.csv"
    sig.to_csv(path)
    with open(path) as fh:
        assert next(csv.reader(fh)) == ["t", "theta", "theta_dot", "theta_ddot"]
    back = DriveSignal.from_csv(path, "angle", hold="zoh")
    assert back.names == sig.names and back.hold == "zoh"
    np.testing.assert_allclose(back.t, t, rtol=1e-9)                 # written with 10 significant digits
    np.testing.assert_allclose(back.values, values, rtol=1e-9)


def test_drive_signal_csv_column_order_and_extra_columns(tmp_path):
    path = tmp_path / "v.csv"
    path.write_text("note,voltage,t\nx,1.5,0\ny,2.5,1\n")
    sig = DriveSignal.from_csv(path, "voltage")
    np.testing.assert_array_equal(sig.t, [0.0, 1.0])
    np.testing.assert_array_equal(sig.values[:, 0], [1.5, 2.5])


@pytest.mark.parametrize("content,kind,match", [
    ("t,torque\n0,1\n", "voltage", "voltage"),                 # missing column names the column
    ("t,theta,theta_dot\n0,1,2\n", "angle", "theta_ddot"),
    ("t,voltage\n0,abc\n", "voltage", "non-numeric"),
    ("t,voltage\n", "voltage", "no data"),
    ("", "voltage", "empty"),
    ("t,voltage\n0,1\n1,nan\n", "voltage", "finite"),
    ("t,voltage\n1,1\n0,1\n", "voltage", "non-decreasing"),
])
def test_drive_signal_csv_errors(tmp_path, content, kind, match):
    path = tmp_path / "in.csv"
    path.write_text(content)
    with pytest.raises(InputError, match=match):
        DriveSignal.from_csv(path, kind)


def test_drive_signal_csv_missing_file(tmp_path):
    with pytest.raises(InputError):
        DriveSignal.from_csv(tmp_path / "nope.csv", "voltage")


# ----------------------------------------------------------------------------- holds, exactly

def _rigid_exact(t, knots, accel, kind):
    """θ(t) for θ̈ piecewise constant (zoh) or piecewise linear (linear) on the knots, θ(0) = θ̇(0) = 0,
    integrated exactly piece by piece (θ̈ held at its last value after the last knot)."""
    th = np.zeros_like(t)
    kn = np.r_[knots, np.inf]
    for n, tt in enumerate(t):
        pos = vel = 0.0
        for k in range(len(knots)):
            a, b = kn[k], min(kn[k + 1], tt)
            if b <= a:
                break
            h = b - a
            a0 = accel[k]
            slope = 0.0
            if kind == "linear" and k + 1 < len(knots):
                slope = (accel[k + 1] - accel[k]) / (kn[k + 1] - kn[k])
            pos += vel * h + a0 * h**2 / 2 + slope * h**3 / 6
            vel += a0 * h + slope * h**2 / 2
        th[n] = pos
    return th


@pytest.mark.parametrize("method", ["cvodes", "idas"])
@pytest.mark.parametrize("hold", ["zoh", "linear"])
def test_holds_give_the_exact_rigid_motion(hold, method):
    """Physical fact: a rigid hub with B = 0 under a torque obeys J θ̈ = T exactly, so a ZOH torque gives a
    piecewise-quadratic θ and a linear torque a piecewise-cubic θ (and θ̇ exactly the integral of T/J).
    Tolerance 1e-9 relative at rtol 1e-11 (polynomial solutions; the integrator restarts at each
    breakpoint of a ZOH signal, and a linear one is exact between samples)."""
    scene = rigid_torque_scene()
    J = scene.inertia_total
    knots = np.array([0.0, 0.3, 0.7, 1.0, 1.6])
    torque = np.array([2.0, -1.0, 0.5, 3.0, 0.0])
    sig = DriveSignal(knots, torque, hold=hold, names=("torque",))
    t_out = np.linspace(0.0, 2.0, 81)
    tr = simulate(scene, sig, 2.0, t_out=t_out, rtol=1e-11, atol=1e-13, method=method)
    assert tr.success
    exact = _rigid_exact(t_out, knots, torque / J, hold)
    scale = np.max(np.abs(exact))
    np.testing.assert_allclose(tr["theta"], exact, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(tr["torque"], sig(t_out)[:, 0], rtol=0, atol=1e-15)
    other = _rigid_exact(t_out, knots, torque / J, "linear" if hold == "zoh" else "zoh")
    assert np.max(np.abs(other - exact)) > 1e-3 * scale              # the two holds are really different


@pytest.mark.parametrize("method", ["rk", "collocation"])
def test_fixed_step_methods_give_the_exact_rigid_motion(method):
    """RK4 and 3-stage Radau collocation integrate a piecewise-cubic theta exactly when their steps meet the
    signal's knots (step 5 ms, knots on a 25 ms output grid); without a step they are refused."""
    scene = rigid_torque_scene()
    knots = np.array([0.0, 0.3, 0.7, 1.0, 1.6])
    torque = np.array([2.0, -1.0, 0.5, 3.0, 0.0])
    sig = DriveSignal(knots, torque, names=("torque",))
    t_out = np.linspace(0.0, 2.0, 81)
    tr = simulate(scene, sig, 2.0, t_out=t_out, method=method, max_step=0.005)
    exact = _rigid_exact(t_out, knots, torque / scene.inertia_total, "linear")
    assert tr.success and tr.stats["nsteps"] == 400
    np.testing.assert_allclose(tr["theta"], exact, rtol=0, atol=1e-10 * np.max(np.abs(exact)))
    with pytest.raises(InputError, match="max_step"):
        simulate(scene, sig, 2.0, method=method)


def test_repeated_time_is_a_jump_equal_to_a_zoh_step():
    """A linear signal with a repeated sample time jumps there: [1 on [0, 0.5), -1 after] as a linear signal
    with the jump equals the two-level ZOH signal; both give the exact piecewise quadratic θ."""
    scene = rigid_torque_scene()
    J = scene.inertia_total
    t_out = np.linspace(0.0, 1.0, 41)
    lin = DriveSignal([0.0, 0.5, 0.5, 1.0], [1.0, 1.0, -1.0, -1.0], names=("torque",))
    zoh = DriveSignal([0.0, 0.5], [1.0, -1.0], hold="zoh", names=("torque",))
    a = simulate(scene, lin, 1.0, t_out=t_out, rtol=1e-11, atol=1e-13)
    b = simulate(scene, zoh, 1.0, t_out=t_out, rtol=1e-11, atol=1e-13)
    exact = np.where(t_out <= 0.5, t_out**2 / 2, 0.125 + 0.5 * (t_out - 0.5) - (t_out - 0.5) ** 2 / 2) / J
    np.testing.assert_allclose(a["theta"], exact, rtol=0, atol=1e-10 * exact.max())
    np.testing.assert_allclose(b["theta"], exact, rtol=0, atol=1e-10 * exact.max())


# ----------------------------------------------------------------------------- simulate()

def test_simulate_errors():
    scene = rigid_torque_scene()
    ok = DriveSignal([0.0], [0.0], names=("torque",))
    with pytest.raises(InputError):
        simulate(scene, DriveSignal([0.0], [[0.0, 0.0, 0.0]], names=("theta", "theta_dot", "theta_ddot")), 1.0)
    for t_end in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(InputError):
            simulate(scene, ok, t_end)
    with pytest.raises(InputError):
        simulate(scene, ok, 1.0, method="rk4")


def test_trajectory_names_and_default_grid():
    scene = load_scene("jsv-1m").with_model(modes=2, shortening="none")
    model = build_model(scene)
    tr = simulate(model, DriveSignal([0.0], [1.0], names=("torque",)), 0.05)
    assert tr.success and tr.message == "ok"
    np.testing.assert_allclose(tr.t, np.linspace(0, 0.05, 51), rtol=0, atol=1e-15)   # default 1 ms grid
    assert tr.state_names == ("theta", "q1", "q2", "theta_dot", "q1_dot", "q2_dot")
    assert "current" not in tr.output_names and "voltage" not in tr.output_names   # torque drive
    assert tr["q2"].shape == tr.t.shape and tr["torque"][0] == 1.0
    with pytest.raises(KeyError):
        tr["no_such_signal"]


def test_angle_drive_state_and_inputs():
    """The angle drive integrates only [q, q̇]; θ, θ̇, θ̈ are inputs and appear in the trajectory."""
    scene = load_scene("jsv-1m").replace("drive.kind", "angle").with_model(modes=1)
    t = np.linspace(0, 1, 11)
    sig = DriveSignal(t, np.c_[0.1 * t**2, 0.2 * t, 0.2 * np.ones_like(t)], names=("theta", "theta_dot", "theta_ddot"))
    tr = simulate(scene, sig, 1.0, t_out=t)
    assert tr.state_names == ("q1", "q1_dot")
    np.testing.assert_allclose(tr["theta"], 0.1 * t**2, rtol=1e-12)
    assert np.all(tr["tip_deflection"][1:] < 0)                        # the arm lags behind the hub


def test_integrator_failure_is_reported():
    """An exploding LIN arm above divergence: either flagged or it really diverged; with
    raise_on_failure a failed run raises SimulationFailed."""
    scene = load_scene("jsv-1m").replace("drive.kind", "angle").with_model(modes=1, shortening="none")
    w1 = build_model(scene).modes.P[0] ** 2 * np.sqrt(756.0 / 4.015)
    Om = 3 * w1
    sig = DriveSignal([0.0, 100.0], [[0.0, Om, 0.0], [100 * Om, Om, 0.0]],
                      names=("theta", "theta_dot", "theta_ddot"))
    x0 = np.array([1e-3, 0.0])
    tr = simulate(scene, sig, 100.0, x0=x0, t_out=np.linspace(0, 100, 11), rtol=1e-6, atol=1e-8)
    if tr.success:
        assert np.nanmax(np.abs(tr["tip_deflection"])) > 1e6
    else:
        assert tr.message
        with pytest.raises(SimulationFailed):
            simulate(scene, sig, 100.0, x0=x0, t_out=np.linspace(0, 100, 11), rtol=1e-6, atol=1e-8,
                     raise_on_failure=True)


# ----------------------------------------------------------------------------- validity

def near_hinged_slew():
    """The near-hinged root (K_e = 1e-3, first hub-locked period 15 s) slewed 45 deg in 4 s: the arm is left
    behind and swings about its root, the slope grows far past NL4's validity (|v_s| > 2 by 8 s)."""
    scene = load_scene("em-Ke0.2").replace("root.K_e", 1e-3)
    return scene, rigid_design(scene, make_profile("cycloidal", np.pi / 4, 4.0)).signal


def test_run_outside_validity_integrates_but_is_flagged():
    """Past NL4's validity the run is flagged, not stopped; this one even reaches a slope of 90 deg at 0.65 s,
    where by default it stops (stop_when_diverged); integrating on, it is still flagged."""
    scene, signal = near_hinged_slew()
    stopped = simulate(scene, signal, 1.0, method="adams")
    assert not stopped.success and "90 deg" in stopped.message and 0.2 < stopped.t[-1] < 1.0
    tr = simulate(scene, signal, 1.0, method="adams", stop_when_diverged=False)
    v = tr.validity
    assert tr.success and tr.message == "ok"                         # the integration itself is fine
    assert not tr.valid and v.level == "NL4" and v.limit_slope_sq == VALIDITY_LIMITS["NL4"] == 0.1
    assert v.max_slope_sq > 0.1 and 0.2 < v.t_exceeded < v.t_max <= 1.0
    assert len(tr.warnings) == 1 and tr.warnings[0].startswith("outside NL4 validity")
    assert 'use shortening = "exact"' in tr.warnings[0]
    summary = tr.to_dict()
    assert summary["valid"] is False and summary["success"] is True and summary["warnings"] == tr.warnings
    assert summary["validity"]["t_exceeded"] == v.t_exceeded
    json.dumps(summary)


def test_stop_when_invalid_ends_the_run_at_the_first_check_past_the_limit():
    scene, signal = near_hinged_slew()
    tr = simulate(scene, signal, 8.0, method="adams", stop_when_invalid=True)
    assert not tr.success and tr.message.startswith("stopped at t = ") and "outside NL4 validity" in tr.message
    assert not tr.valid and tr.t[-1] < 1.0 and tr.t[-1] - tr.validity.t_exceeded <= 8.0 / 50 + 1e-9
    with pytest.raises(SimulationFailed):
        simulate(scene, signal, 8.0, method="adams", stop_when_invalid=True, raise_on_failure=True)


def test_run_within_validity_and_rigid_runs_are_valid():
    scene = load_scene("jsv-1m").with_model(modes=1)
    sig = DriveSignal([0.0, 0.1], [10.0, 0.0], names=("torque",))
    tr = simulate(scene, sig, 0.2, stop_when_invalid=True)
    assert tr.success and tr.valid and tr.warnings == [] and tr.validity.message.startswith("within NL4 validity")
    assert tr.stats["segments"] >= 50                                  # the checks cut the horizon
    rigid = simulate(rigid_torque_scene(), sig, 0.2)
    assert rigid.valid and rigid.validity.limit_slope_sq is None and rigid.validity.max_slope_sq == 0.0


# ----------------------------------------------------------------------------- command line

def _run(*args):
    return subprocess.run(flexarm_cmd() + list(args), capture_output=True, text=True, timeout=300)


def test_cli_simulate_writes_trajectory_csv(tmp_path):
    t = np.linspace(0.0, 0.1, 11)
    sig = DriveSignal(t, 5.0 * t / 0.1)                                 # 0 -> 5 V ramp
    inp = tmp_path / "v.csv"
    sig.to_csv(inp)
    out = tmp_path / "run"
    scene_path = tmp_path / "em1.toml"
    scene = load_scene("em-cantilever").with_model(modes=1)
    scene_path.write_text(scene_to_toml(scene))
    res = _run("simulate", str(scene_path), "--input", str(inp), "--t-end", "0.2", "--out", str(out))
    assert res.returncode == 0, res.stderr
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[:9] == TRAJ_COLUMNS
    assert set(header[9:]) == {"q1", "q1_dot"}
    data = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(data[:, 0], np.linspace(0, 0.2, 201), rtol=0, atol=1e-12)
    ref = simulate(scene, sig, 0.2)
    for k, name in enumerate(TRAJ_COLUMNS[1:], start=1):
        np.testing.assert_allclose(data[:, k], ref[name], rtol=1e-8, atol=1e-12 * max(1.0, np.abs(ref[name]).max()))
    np.testing.assert_allclose(data[:, header.index("voltage")], sig(data[:, 0])[:, 0], rtol=1e-9)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is True and summary["t_end"] == pytest.approx(0.2)
    assert summary["final_theta"] == pytest.approx(ref["theta"][-1], rel=1e-8)


def test_cli_simulate_bad_input_exit_code_2(tmp_path):
    inp = tmp_path / "bad.csv"
    inp.write_text("t,torque\n0,1\n")
    res = _run("simulate", "em-cantilever", "--input", str(inp), "--t-end", "0.1", "--out", str(tmp_path / "o"))
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "voltage" in lines[0]
    assert "Traceback" not in res.stderr


def test_a_diverging_linear_arm_stops_within_seconds_with_the_partial_trajectory():
    """The linear model (no shortening) of the 10 m spin-up arm at 6 rad/s (12 x its first frequency, 0.48 rad/s)
    must diverge: nothing stiffens it. By default the run stops at the first output time where the slope passes
    90 deg (v_s^2 >= 1) or the tip deflection grows longer than the arm, in seconds (it ran for more than 10
    minutes following the exponential growth), with the trajectory up to there and a message saying when and
    why; the validity report flags it. The quartic model (geometric stiffening) runs the same input to the end."""
    import time
    from test_dynamics import spin_up, ten_metre_scene
    signal = spin_up(6.0, 60.0, 150.0)
    start = time.perf_counter()
    tr = simulate(ten_metre_scene("none", 1), signal, 150.0)
    assert time.perf_counter() - start < 30.0
    assert not tr.success and "stopped at t =" in tr.message and "90 deg" in tr.message
    assert 5.0 < tr.t[-1] < 150.0 and tr.t.size == tr.x.shape[0] == tr.y.shape[0]
    slope_sq = tr["max_slope_sq"]
    assert slope_sq[-1] >= 1.0 and np.all(slope_sq[:-1] < 1.0)     # stopped at the first output time past it
    assert not tr.valid and tr.warnings
    stiff = simulate(ten_metre_scene("quartic", 1), signal, 150.0, t_out=np.linspace(0, 150.0, 301))
    assert stiff.success and stiff.t[-1] == 150.0
