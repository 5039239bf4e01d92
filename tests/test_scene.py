"""Scene files (model/scene.py): presets, TOML round trip, validation errors that name the dotted
field, and the scene-related command line (`flexarm presets`, `flexarm show`)."""
from __future__ import annotations

import copy
import json
import math
import shutil
import subprocess
import sys

import pytest

from model.errors import SceneError
from model.scene import Scene, load_scene, preset_names, scene_from_dict, scene_to_toml

EXPECTED_PRESETS = {"em-cantilever", "em-cantilever-eta45", "em-Ke0.2", "em-Ke0.2-eta45", "em-Ke100-eta45",
                    "em-payload", "jsv-1m", "jsv-3m", "lab-link"}

VALID = {
    "arm": {"length": 1.0, "rho": 1.35, "EI": 75.0},
    "hub": {"radius": 0.05, "mass": 3.18},
    "root": {"K_e": "inf", "attachment_deg": 0.0},
    "payload": {"mass": 0.0, "inertia": 0.0},
    "motor": {"R_a": 1.25, "L_a": 0.0026, "K_m": 0.056, "K_b": 0.056, "B": 0.0067},
    "drive": {"kind": "voltage"},
    "model": {"modes": 3, "shortening": "quartic"},
}


def flexarm_cmd() -> list[str]:
    exe = shutil.which("flexarm")
    return [exe] if exe else [sys.executable, "-m", "ocp.cli"]


def run_cli(*args, timeout=120):
    return subprocess.run(flexarm_cmd() + list(args), capture_output=True, text=True, timeout=timeout)


DELETE = object()   # marker: remove the key


def with_change(table, key, value):
    data = copy.deepcopy(VALID)
    if value is DELETE:
        del data[table][key]
    else:
        data.setdefault(table, {})[key] = value
    return data


# ----------------------------------------------------------------------------- presets

def test_presets_are_listed():
    assert set(preset_names()) == EXPECTED_PRESETS
    assert preset_names() == sorted(preset_names())


@pytest.mark.parametrize("name", sorted(EXPECTED_PRESETS))
def test_every_preset_loads_and_round_trips_through_toml(name, tmp_path):
    scene = load_scene(name)
    assert isinstance(scene, Scene) and scene.name == name
    path = tmp_path / f"{name}.toml"
    path.write_text(scene_to_toml(scene))
    again = load_scene(path)
    assert again == scene                       # every field, K_e = inf included, and the name (file stem)
    assert scene_to_toml(again) == scene_to_toml(scene)


def test_preset_physical_values():
    """Spot checks of the paper parameter sets (spec §10): clamped root, disk hub inertia, J_tot."""
    s = load_scene("em-cantilever")
    assert math.isinf(s.root.K_e) and s.root.clamped
    assert s.hub.inertia == pytest.approx(0.5 * 3.18 * 0.05**2)
    l, rho, R = 1.0, 1.35, 0.05
    assert s.inertia_total == pytest.approx(s.hub.inertia + rho * (l**3 / 3 + R * l**2 + R**2 * l), rel=1e-14)
    j = load_scene("jsv-3m")
    assert (j.arm.length, j.arm.rho, j.arm.EI, j.drive.kind, j.motor.B) == (3.0, 4.015, 756.0, "torque", 0.0)


def test_scene_from_dict_valid_and_defaults():
    s = scene_from_dict(VALID)
    assert s.model.modes == 3 and s.model.coupling is True and s.model.level == "NL4"
    minimal = scene_from_dict({"arm": {"length": 2.0, "rho": 1.0, "EI": 10.0}, "drive": {"kind": "torque"}})
    assert minimal.hub.inertia == 0 and math.isinf(minimal.root.K_e) and minimal.payload.mass == 0


def test_levels():
    s = scene_from_dict(VALID)
    assert [s.with_model(**kw).model.level for kw in
            (dict(rigid=True), dict(shortening="none", linearized=True), dict(shortening="none"),
             dict(shortening="quartic"), dict(shortening="exact"))] == ["RIGID", "LIN0", "LIN", "NL4", "NLX"]


# ----------------------------------------------------------------------------- validation

BAD = [
    # (table, key, value, dotted field named in the error)
    ("arm", "colour", "red", "arm.colour"),                 # unknown key
    ("arm", "EI", DELETE, "arm.EI"),                        # missing key
    ("arm", "length", DELETE, "arm.length"),
    ("drive", "kind", DELETE, "drive.kind"),
    ("motor", "R_a", DELETE, "motor.R_a"),                  # required for a voltage drive
    ("arm", "length", 0.0, "arm.length"),                   # non-positive
    ("arm", "length", -1.0, "arm.length"),
    ("arm", "rho", 0, "arm.rho"),
    ("arm", "EI", -75.0, "arm.EI"),
    ("motor", "R_a", 0.0, "motor.R_a"),
    ("hub", "mass", -1.0, "hub.mass"),                      # negative masses / inertias
    ("payload", "mass", -0.1, "payload.mass"),
    ("payload", "inertia", -1e-3, "payload.inertia"),
    ("hub", "radius", -0.05, "hub.radius"),
    ("root", "K_e", 0.0, "root.K_e"),                       # K_e <= 0 and not a number
    ("root", "K_e", -3.0, "root.K_e"),
    ("root", "K_e", "abc", "root.K_e"),
    ("root", "K_e", float("nan"), "root.K_e"),
    ("model", "modes", 0, "model.modes"),                   # modes outside 1..8
    ("model", "modes", 9, "model.modes"),
    ("model", "modes", 2.0, "model.modes"),
    ("model", "modes", True, "model.modes"),
    ("drive", "kind", "speed", "drive.kind"),               # unknown drive
    ("model", "shortening", "cubic", "model.shortening"),
    ("arm", "length", "1.0", "arm.length"),                 # wrong types
    ("arm", "EI", [75.0], "arm.EI"),
    ("model", "coupling", 1, "model.coupling"),
    ("model", "inductance", "yes", "model.inductance"),
    ("drive", "kind", 3, "drive.kind"),
    ("arm", "EI", float("nan"), "arm.EI"),                  # NaN / inf
    ("arm", "rho", float("inf"), "arm.rho"),
    ("motor", "L_a", float("nan"), "motor.L_a"),
    ("root", "attachment_deg", float("nan"), "root.attachment_deg"),
    ("motor", "efficiency", 1.5, "motor.efficiency"),
    ("model", "damping", -0.1, "model.damping"),
]


@pytest.mark.parametrize("table,key,value,field", BAD, ids=[f"{t}.{k}={v!r}" if v is not DELETE else f"{t}.{k}-missing"
                                                            for t, k, v, _ in BAD])
def test_invalid_scene_raises_scene_error_naming_the_field(table, key, value, field):
    with pytest.raises(SceneError) as info:
        scene_from_dict(with_change(table, key, value))
    assert info.value.field == field
    assert field in str(info.value)


def test_unknown_table_and_missing_table():
    data = copy.deepcopy(VALID)
    data["gearbox"] = {"ratio": 3}
    with pytest.raises(SceneError) as info:
        scene_from_dict(data)
    assert info.value.field == "gearbox" and "gearbox" in str(info.value)
    data = copy.deepcopy(VALID)
    del data["arm"]
    with pytest.raises(SceneError) as info:
        scene_from_dict(data)
    assert info.value.field == "arm"
    with pytest.raises(SceneError):
        scene_from_dict({**copy.deepcopy(VALID), "arm": 3.0})       # a table that is not a table


def test_inconsistent_combinations():
    """Combinations the spec excludes: LIN0 needs shortening none; an inductive voltage drive needs L_a > 0;
    a rigid arm under a prescribed angle has no dynamics."""
    with pytest.raises(SceneError) as info:
        scene_from_dict(with_change("model", "linearized", True))
    assert info.value.field == "model.linearized"
    with pytest.raises(SceneError) as info:
        scene_from_dict(with_change("motor", "L_a", 0.0))
    assert info.value.field == "motor.L_a"
    data = with_change("drive", "kind", "angle")
    data["model"]["rigid"] = True
    with pytest.raises(SceneError) as info:
        scene_from_dict(data)
    assert info.value.field == "model.rigid"


def test_toml_nan_and_unknown_key_from_a_file(tmp_path):
    text = scene_to_toml(load_scene("jsv-1m")).replace("EI = 756.0", "EI = nan")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert info.value.field == "arm.EI"
    path.write_text("[arm]\nlength = 1.0\nrho = 1.0\nEI = 1.0\nwidth = 2\n[drive]\nkind = \"torque\"\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert info.value.field == "arm.width"
    path.write_text("[arm\nlength = ")
    with pytest.raises(SceneError):
        load_scene(path)
    with pytest.raises(SceneError):
        load_scene(tmp_path / "does-not-exist.toml")


def test_replace():
    s = load_scene("em-cantilever")
    t = s.replace("arm.EI", 1e6)
    assert t.arm.EI == 1e6 and s.arm.EI == 75.0                    # a copy; the original is frozen
    assert s.replace("root.K_e", "inf") == s
    assert s.replace("root.K_e", 0.2).root.K_e == 0.2
    for dotted, value in (("arm.stiffness", 1.0), ("gearbox.ratio", 2.0), ("arm", 1.0), ("EI", 1.0)):
        with pytest.raises(SceneError) as info:
            s.replace(dotted, value)
        assert dotted in str(info.value)
    for dotted, value in (("arm.EI", -1.0), ("arm.EI", float("nan")), ("model.modes", 9), ("root.K_e", "abc"),
                          ("payload.mass", -1.0), ("drive.kind", "speed")):
        with pytest.raises(SceneError) as info:
            s.replace(dotted, value)
        assert info.value.field == dotted


def test_scene_is_hashable_and_immutable():
    s = load_scene("em-cantilever")
    assert hash(s) == hash(load_scene("em-cantilever"))
    with pytest.raises(Exception):
        s.arm.EI = 1.0  # type: ignore[misc]


# ----------------------------------------------------------------------------- command line

def test_cli_presets():
    res = run_cli("presets")
    assert res.returncode == 0, res.stderr
    assert set(res.stdout.split()) == EXPECTED_PRESETS


def test_cli_show_json():
    res = run_cli("show", "em-cantilever", "--json")
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert {"scene", "inertia_total", "modes"} <= set(info)
    assert info["inertia_total"] == pytest.approx(load_scene("em-cantilever").inertia_total, rel=1e-12)
    assert info["scene"]["arm"] == {"length": 1.0, "rho": 1.35, "EI": 75.0}
    assert len(info["modes"]) == 3
    beta = 75.0 / 1.35
    for m, P in zip(info["modes"], (1.875104068711961, 4.694091132974175, 7.854757438237613)):
        assert {"P", "omega_rad_s", "f_hz"} <= set(m)
        assert m["P"] == pytest.approx(P, rel=1e-10)                 # clamped-free roots
        assert m["omega_rad_s"] == pytest.approx(P**2 * math.sqrt(beta), rel=1e-10)
        assert m["f_hz"] == pytest.approx(m["omega_rad_s"] / (2 * math.pi), rel=1e-12)


def test_cli_show_text():
    res = run_cli("show", "jsv-1m")
    assert res.returncode == 0, res.stderr
    assert "jsv-1m" in res.stdout and "inertia" in res.stdout


@pytest.mark.parametrize("content,field", [
    ("[arm]\nlength = -1.0\nrho = 1.0\nEI = 1.0\n[drive]\nkind = \"torque\"\n", "arm.length"),
    ("[arm]\nlength = 1.0\nrho = 1.0\nEI = 1.0\n[drive]\nkind = \"torque\"\n[root]\nK_e = 0\n", "root.K_e"),
    ("[arm]\nlength = 1.0\nrho = 1.0\nEI = 1.0\n[drive]\nkind = \"torque\"\n[model]\nmodes = 9\n", "model.modes"),
])
def test_cli_bad_scene_file_exit_code_2_and_one_line(tmp_path, content, field):
    path = tmp_path / "bad.toml"
    path.write_text(content)
    res = run_cli("show", str(path))
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert field in lines[0]
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout


def test_cli_unknown_preset_exit_code_2():
    res = run_cli("show", "no-such-scene")
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert len([ln for ln in res.stderr.splitlines() if ln.strip()]) == 1


def test_value_reads_a_field_by_its_dotted_name_as_replace_writes_it():
    scene = load_scene("em-Ke0.2")
    assert scene.value("arm.EI") == scene.arm.EI and scene.value("root.K_e") == scene.root.K_e
    assert scene.replace("payload.mass", 0.05).value("payload.mass") == 0.05
    for name in ("arm.mass", "arm", "wing.EI"):          # a property, a table, no table: not fields
        with pytest.raises(SceneError, match=f"^{name} = None: unknown scene field"):
            scene.value(name)
