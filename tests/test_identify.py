"""flexarm identify: parameters recovered from data (same model, other model), a degenerate fit reported as such,
and every bad input as one error line."""

import json
import math

import numpy as np
import pytest

from model.analysis import coupled_frequencies
from model.dynamics import build_model
from model.scene import load_scene, scene_to_toml
from ocp.cli import main
from ocp.identify import identify
from ocp.inverse import rigid_design
from ocp.measurements import Measurements, noise_estimate, simulated_measurements
from ocp.profiles import make_profile
from ocp.verify import high_fidelity


def _slew(scene, T, theta=math.radians(45.0)):
    return rigid_design(scene, make_profile("cycloidal", theta, T)).signal


def test_noise_estimate_recovers_white_noise_on_a_slew():
    # 1 mA on a 1 kHz current record: the smooth signal's second difference (~i'' dt^2 ~ 1e-5 A) is far below
    # sqrt(6) mA, so the estimate is the noise to its sampling error (~1/sqrt(n) = 1.3 % for n = 6000, MAD: ~2 %)
    t = np.linspace(0.0, 6.0, 6001)
    clean = 5.0 * np.sin(2 * np.pi * 0.5 * t) + 0.01 * np.sin(2 * np.pi * 9.0 * t)
    noisy = clean + 1e-3 * np.random.default_rng(1).standard_normal(t.size)
    assert noise_estimate(noisy) == pytest.approx(1e-3, rel=0.06)


def test_cli_recovers_the_parameters_of_self_generated_noiseless_data(tmp_path):
    """Data from the fitted model itself (2 modes), EI 8 % and K_e 15 % off the start: the fit lands on the truth
    to the integration's accuracy. 1e-4 relative: CVODES at rtol 1e-8 floors the cost at ~1e-6 relative in the
    values; a fit stuck at a wrong phase is percents off. (No interval is checked: without noise the residuals
    are the integration error, and the std says only that the data fix the values to that level.)"""
    scene = load_scene("em-Ke0.2").with_model(modes=2)
    truth = scene.replace("arm.EI", 75.0 * 1.08).replace("root.K_e", 0.2 * 0.85)
    t = np.linspace(0.0, 2.0, 2001)
    data = simulated_measurements(truth, _slew(scene, 0.8), t, {"theta": 0.0, "current": 0.0})
    scene_file, data_file, out = tmp_path / "guess.toml", tmp_path / "data.csv", tmp_path / "out"
    scene_file.write_text(scene_to_toml(scene))
    data.to_csv(data_file)
    code = main(["identify", str(scene_file), "--data", str(data_file), "--fit", "arm.EI,root.K_e", "--out",
                 str(out)])
    summary = json.loads((out / "summary.json").read_text())
    assert code == 0 and summary["status"] == "ok"
    params = summary["parameters"]
    assert params["arm.EI"]["value"] == pytest.approx(75.0 * 1.08, rel=1e-4)
    assert params["root.K_e"]["value"] == pytest.approx(0.2 * 0.85, rel=1e-4)
    identified = load_scene(out / "identified.toml")
    assert identified.arm.EI == pytest.approx(params["arm.EI"]["value"], rel=1e-12)
    f1_true = coupled_frequencies(build_model(truth))[0] / (2 * math.pi)
    assert summary["f1_hz"] == pytest.approx(f1_true, rel=1e-5)
    assert set(summary["rms_residual"]) == {"theta", "current"}
    assert summary["robust_band"].startswith("arm.EI=") and ",root.K_e=" in summary["robust_band"]
    assert (out / "fit.png").stat().st_size > 10_000


def test_a_field_pair_with_only_a_ratio_in_the_data_is_reported_not_identifiable():
    """With an algebraic current (no inductance) the hub torque is (n eta K_m / R_a)(V - n K_b theta_dot): from the
    angle alone only K_m / R_a is determined. Both are reported as not identifiable (no std), not as numbers."""
    scene = load_scene("em-Ke0.2").with_model(modes=1, inductance=False)
    t = np.linspace(0.0, 2.0, 1001)
    data = simulated_measurements(scene, _slew(scene, 1.0), t, {"theta": 1e-5})
    result = identify(scene, data, "motor.R_a,motor.K_m")
    assert not any(result.identifiable.values())
    assert result.status.startswith("not identifiable")
    assert "motor.R_a (only a combination with motor.K_m is determined" in result.status
    summary = result.to_dict()
    assert summary["parameters"]["motor.K_m"]["std"] is None
    assert summary["robust_band"] == ""
    # the pair moves together: K_m / R_a stays what the data say (to the 1e-5 rad noise: ~1e-4 relative)
    ratio = result.value[1] / result.value[0]
    assert ratio == pytest.approx(scene.motor.K_m / scene.motor.R_a, rel=1e-3)


@pytest.mark.slow
def test_other_model_noisy_data_meets_the_identification_targets():
    """The issue's targets: data from the 6-mode exact-shortening model with 1 mA / 1e-5 rad noise under a rigid
    cycloidal voltage, 6 s at 1 kHz; the start 10 % off in EI and 25 % in K_e; a 2-mode fit."""
    preset = load_scene("em-Ke0.2")
    truth = high_fidelity(preset)
    guess = preset.replace("arm.EI", 75.0 * 0.9).replace("root.K_e", 0.25)
    t = np.linspace(0.0, 6.0, 6001)
    data = simulated_measurements(truth, _slew(guess, 2.0), t, {"theta": 1e-5, "current": 1e-3}, rtol=1e-9)
    f1_true = coupled_frequencies(build_model(truth))[0] / (2 * math.pi)
    result = identify(guess, data, "arm.EI,root.K_e")
    assert result.status == "ok"
    for k, (name, true, tol) in enumerate((("arm.EI", 75.0, 0.02), ("root.K_e", 0.2, 0.10))):
        assert result.value[k] == pytest.approx(true, rel=tol)
        lo, hi = result.ci95[k]
        assert lo <= true <= hi, name
    assert result.f1_hz == pytest.approx(f1_true, rel=0.005)
    current_only = Measurements.of(t, data.drive.values, ("current",), data["current"][:, None])
    result = identify(guess, current_only, "arm.EI,root.K_e")
    assert result.f1_hz == pytest.approx(f1_true, rel=0.01)
    assert result.f1_from_current_hz == pytest.approx(f1_true, rel=0.01)


def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


@pytest.fixture
def good_rows():
    t = np.arange(12) * 1e-3
    return [(tk, 1.0, 0.0, 0.1) for tk in t]


@pytest.mark.parametrize("case, header, edit, fit, expect", [
    ("missing input column", ("t", "theta", "current"), None, "arm.EI", "voltage = (missing)"),
    ("non-monotone t", ("t", "voltage", "theta", "current"), (5, 0, 0.001), "arm.EI", "t = 0.001"),
    ("NaN", ("t", "voltage", "theta", "current"), (4, 3, "nan"), "arm.EI", "current = nan"),
    ("no measured column", ("t", "voltage", "tip", "i"), None, "arm.EI", "no measured column"),
    ("unknown field", ("t", "voltage", "theta", "current"), None, "arm.stiffness", "arm.stiffness"),
    ("not fittable", ("t", "voltage", "theta", "current"), None, "arm.length", "arm.length = 1.0: cannot be"),
    ("bounds exclude the initial value", ("t", "voltage", "theta", "current"), None, "arm.EI=80:90",
     "arm.EI = 75.0: the scene's value is outside the bounds 80:90"),
    ("bad bounds", ("t", "voltage", "theta", "current"), None, "root.K_e=0.3:0.1", "root.K_e = 0.3:0.1"),
])
def test_bad_input_is_one_error_line(tmp_path, capsys, good_rows, case, header, edit, fit, expect):
    rows = [list(r[:len(header)]) for r in good_rows]
    if edit is not None:
        rows[edit[0]][edit[1]] = edit[2]
    data = _csv(tmp_path / "data.csv", header, rows)
    code = main(["identify", "em-Ke0.2", "--data", str(data), "--fit", fit, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, (case, err)
    assert err[0].startswith("flexarm: error: ") and expect in err[0], (case, err[0])


def test_a_motor_field_of_a_torque_drive_cannot_be_fitted(tmp_path, capsys):
    data = _csv(tmp_path / "data.csv", ("t", "torque", "theta"), [(k * 1e-3, 0.1, 0.0) for k in range(12)])
    scene = tmp_path / "torque.toml"
    scene.write_text(scene_to_toml(load_scene("em-Ke0.2").replace("drive.kind", "torque")))
    code = main(["identify", str(scene), "--data", str(data), "--fit", "motor.K_m"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "motor.K_m = 0.056: a torque-driven model" in err[0]
