"""The `flexarm slew` command: an impossible request fails with one line; a full run writes its folder."""

import json

import pytest

from model.scene import load_scene, scene_to_toml
from ocp.cli import main


def test_impossible_slew_exits_nonzero_with_one_line(tmp_path, capsys):
    """The stages printed before the feasibility check fails are progress lines ("flexarm: [  0.3 s] ..."); the
    error is one line, the last; --quiet leaves only that line."""
    code = main(["slew", "em-Ke0.2", "--angle-deg", "45", "--time", "0.3", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if line.startswith("flexarm: error:")]
    assert code == 2 and len(errors) == 1 and err[-1] == errors[0]
    assert all(line.startswith("flexarm: [") for line in err[:-1])
    assert "shortest feasible time" in errors[0] and "Traceback" not in "".join(err)
    code = main(["slew", "em-Ke0.2", "--angle-deg", "45", "--time", "0.3", "--out", str(tmp_path), "--quiet"])
    assert code == 2 and capsys.readouterr().err.strip().splitlines() == errors


@pytest.mark.slow
def test_slew_writes_inputs_summary_and_figures(tmp_path, capsys):
    """The whole main job on a scene file: lab-link with 1 mode (its high-fidelity check then has 4 modes; the
    preset's 3 + 3 cost 2 min here, and the residual targets on the 3-mode preset are test_slew's)."""
    scene_file = tmp_path / "lab-link-1mode.toml"
    scene_file.write_text(scene_to_toml(load_scene("lab-link").with_model(modes=1)))
    code = main(["slew", str(scene_file), "--angle-deg", "90", "--time", "0.6", "--K", "60", "--out", str(tmp_path),
                 "--insensitivity-points", "5"])
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    for name in ("rigid", "zv", "zvd", "ei", "mzv", "ei2", "optimal"):
        assert (tmp_path / f"{name}_input.csv").is_file()
        entry = summary[name]
        for key in ("residual_amplitude", "angle_error", "peak_voltage", "peak_current", "within_limits", "verified",
                    "verdict"):
            assert key in entry
        assert (tmp_path / f"{name}_trajectory_hifi.csv").is_file() and set(entry["verdict"]) == {"same",
                                                                                                 "high_fidelity"}
    # the rigid design's checks are the optimal slew's own (the baselines' forked jobs skip them), and so is the
    # insensitivity curve's yardstick
    assert summary["rigid"]["high_fidelity_residual_amplitude"] == summary["optimal"]["rigid_residual"]["high_fidelity"]
    assert summary["rigid"]["residual_amplitude"] == summary["optimal"]["rigid_residual"]["same"]
    assert summary["insensitivity"]["yardstick"] == summary["rigid"]["residual_amplitude"]
    assert summary["zvd"]["shaper_frequency_hz"] > 0 and summary["zvd"]["shaper_damping"] > 0
    assert summary["optimal"]["solver"] in ("fatrop", "ipopt") and summary["optimal"]["within_limits"]
    assert summary["optimal"]["verified"]
    curve = summary["insensitivity"]
    assert curve["field"] == "arm.EI" and len(curve["factors"]) == 6 and 1.0 in curve["factors"]   # 5 and nominal
    for name in ("rigid", "zvd", "optimal"):      # at the nominal, every curve is the design's own verification
        assert curve["residual_amplitude"][name][curve["factors"].index(1.0)] == summary[name]["residual_amplitude"]
    assert set(curve["residual_amplitude"]) == set(
        ("rigid", "zv", "zvd", "ei", "mzv", "ei2", "optimal"))
    assert (tmp_path / "insensitivity.png").is_file() and (tmp_path / "comparison.png").is_file()
    assert summary["optimal"]["residual_amplitude"] < summary["zvd"]["residual_amplitude"]
    header = (tmp_path / "optimal_input.csv").read_text().splitlines()[0]
    assert header == "t,voltage"
    assert "optimal" in capsys.readouterr().out
