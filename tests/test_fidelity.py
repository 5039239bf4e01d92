"""Automatic model fidelity (model/fidelity.py) and its scene keys (``[model] fidelity = "auto"``, ``tolerance``).

The choices are checked against physics a user can follow: a gentle slew of a stiff arm needs few modes and no
shortening, a fast slew of the long JSV arm (slopes of ~50 deg) needs the exact shortening, a tighter tolerance
needs more modes, a slow electrical pole (L_a = 0.1 H) is kept where a fast one is dropped; and the estimated
error is compared with the actual difference of a re-simulation at the next higher fidelity.
"""
from __future__ import annotations

import copy
import json
import math

import pytest

from model.errors import SceneError
from model.fidelity import SHARE, check_fidelity, choose_fidelity, next_higher, resolve_fidelity
from model.scene import DEFAULT_TOLERANCE, load_scene, preset_names, scene_from_dict, scene_to_toml
from model.simulate import simulate
from ocp.inverse import rigid_design
from ocp.profiles import make_profile

EM = "em-cantilever"
VALID = {"arm": {"length": 1.0, "rho": 1.35, "EI": 75.0}, "hub": {"radius": 0.05, "mass": 3.18},
         "motor": {"R_a": 1.25, "L_a": 0.0026, "K_m": 0.056, "K_b": 0.056, "B": 0.0067},
         "drive": {"kind": "voltage"}, "model": {"fidelity": "auto"}}


def slew(scene, angle, T):
    """The rigid inverse-dynamics cycloidal design of ``angle`` [rad] in ``T`` [s] on the scene."""
    return rigid_design(scene, make_profile("cycloidal", angle, T)).signal


def with_model(**changes):
    data = copy.deepcopy(VALID)
    data["model"].update(changes)
    return data


# ----------------------------------------------------------------------------- scene keys

def test_auto_scene_round_trips_and_fixed_scenes_keep_their_files(tmp_path):
    scene = scene_from_dict(with_model(tolerance=0.02), name="auto")
    assert scene.model.auto and scene.model.tolerance == 0.02
    path = tmp_path / "auto.toml"
    path.write_text(scene_to_toml(scene))
    assert load_scene(path) == scene
    text = scene_to_toml(scene)
    assert 'fidelity = "auto"' in text and "tolerance = 0.02" in text
    for name in preset_names():                      # the default "fixed" is not written: files stay as they were
        assert "fidelity" not in scene_to_toml(load_scene(name)) and "tolerance" not in scene_to_toml(load_scene(name))
    assert scene_from_dict(VALID).model.tolerance is None        # DEFAULT_TOLERANCE applies


@pytest.mark.parametrize("changes,field", [
    ({"fidelity": "sometimes"}, "model.fidelity"),
    ({"fidelity": 1}, "model.fidelity"),
    ({"tolerance": 0.0}, "model.tolerance"),
    ({"tolerance": -0.01}, "model.tolerance"),
    ({"tolerance": 0.9}, "model.tolerance"),            # above the range (0.5)
    ({"tolerance": 1e-7}, "model.tolerance"),           # below the range (1e-4)
    ({"tolerance": float("nan")}, "model.tolerance"),
    ({"tolerance": float("inf")}, "model.tolerance"),
    ({"tolerance": "1 %"}, "model.tolerance"),
    ({"tolerance": True}, "model.tolerance"),
    ({"fidelity": "fixed", "tolerance": 0.01}, "model.tolerance"),   # a tolerance only means something with auto
    ({"rigid": True}, "model.fidelity"),
    ({"shortening": "none", "linearized": True}, "model.fidelity"),
    ({"fidelty": "auto"}, "model.fidelty"),             # unknown keys stay errors
])
def test_bad_fidelity_keys_name_the_field(changes, field):
    with pytest.raises(SceneError) as info:
        scene_from_dict(with_model(**changes))
    assert info.value.field == field, str(info.value)


def test_auto_scene_without_inductance_in_the_motor_is_valid_and_resolves_without_it():
    """L_a = 0 with the default inductance = true is an error for a fixed scene, not for an auto one: auto
    chooses the inductance, and with L_a = 0 there is none to keep."""
    data = copy.deepcopy(VALID)
    data["motor"]["L_a"] = 0.0
    scene = scene_from_dict(data)
    with pytest.raises(SceneError):
        scene_from_dict({**data, "model": {}})
    choice = choose_fidelity(scene, slew(scene, math.pi / 4, 4.0), 8.0)
    assert choice.scene.model.inductance is False and not choice.scene.model.auto


def test_simulate_refuses_an_unresolved_auto_scene():
    scene = load_scene(EM).replace("model.fidelity", "auto")
    with pytest.raises(SceneError) as info:
        simulate(scene, slew(scene, math.pi / 4, 4.0), 0.1)
    assert info.value.field == "model.fidelity" and "resolve_fidelity" in str(info.value)


def test_choose_fidelity_errors_name_the_field():
    scene = load_scene(EM)
    signal = slew(scene, math.pi / 4, 4.0)
    for bad in (0.0, -1.0, 2.0, math.nan, "0.01"):
        with pytest.raises(SceneError) as info:
            choose_fidelity(scene, signal, 8.0, tolerance=bad)
        assert info.value.field == "model.tolerance"
    with pytest.raises(SceneError) as info:
        choose_fidelity(scene.with_model(rigid=True), signal, 8.0)
    assert info.value.field == "model.rigid"


# ----------------------------------------------------------------------------- the choices

def test_gentle_slew_of_a_stiff_arm_needs_few_modes_and_no_shortening():
    """45 deg in 8 s on the cantilever (first coupled mode 16 Hz, slopes < 0.1 deg) at 5 %: one or two modes,
    the linear arm, no inductance (its 2 ms pole is far faster than the input)."""
    scene = load_scene(EM)
    choice = choose_fidelity(scene, slew(scene, math.pi / 4, 8.0), 16.0, tolerance=0.05)
    fid = choice.scene.model
    assert fid.modes <= 2 and fid.shortening == "none" and fid.inductance is False
    assert choice.estimated_error <= 0.05 and choice.expected_max_slope_sq < 1e-5
    assert not choice.scene.model.auto and choice.scene.model.tolerance is None


def test_fast_slew_of_the_long_arm_needs_exact_shortening():
    """pi/2 in 1 s on the JSV 3 m arm: slopes up to ~50 deg (v_s^2 ~ 0.6), beyond NL4's validity: NLX, and at
    least 3 modes (the light hub: slow coupled convergence, spec §5.6)."""
    scene = load_scene("jsv-3m")
    choice = choose_fidelity(scene, slew(scene, math.pi / 2, 1.0), 3.0, tolerance=0.01)
    assert choice.scene.model.shortening == "exact" and choice.scene.model.modes >= 3
    assert choice.expected_max_slope_sq > 0.1
    gentle = choose_fidelity(scene, slew(scene, math.pi / 6, 2.0), 4.0, tolerance=0.01)
    assert gentle.scene.model.shortening == "quartic"       # the papers' case: the centrifugal stiffening counts
    assert gentle.errors["level"] < 0.01 * SHARE["level"]


def test_tighter_tolerance_needs_more_modes():
    scene = load_scene(EM)
    signal = slew(scene, math.pi / 4, 4.0)
    modes = [choose_fidelity(scene, signal, 8.0, tol).scene.model.modes for tol in (0.05, 0.01, 0.001)]
    assert modes == sorted(modes) and modes[0] < modes[-1]
    fine = choose_fidelity(scene, signal, 8.0, 0.001)
    assert fine.estimated_error <= 0.001 and fine.mode_errors[fine.scene.model.modes - 1] > 0.0005


def test_slow_electrical_pole_is_kept_where_a_fast_one_is_dropped():
    """At 5 %: the paper's L_a = 2.6 mH (pole 2 ms) is dropped, 0.1 H (80 ms, against a 4 s slew with a
    16 Hz arm) is kept; the reasons name the electrical time constant."""
    scene = load_scene(EM)
    fast = choose_fidelity(scene, slew(scene, math.pi / 4, 4.0), 8.0, 0.05)
    slow_scene = scene.replace("motor.L_a", 0.1)
    slow = choose_fidelity(slow_scene, slew(slow_scene, math.pi / 4, 4.0), 8.0, 0.05)
    assert fast.scene.model.inductance is False and slow.scene.model.inductance is True
    assert any(r.startswith("inductance: kept") and "L_a/R_a = 0.08" in r for r in slow.reasons)


def test_estimated_error_agrees_with_the_re_simulation():
    """The check re-simulates the choice and the next higher fidelity (one more mode, quartic shortening, the
    inductance): the actual difference is within the tolerance and within a factor 2 of the estimate."""
    scene = load_scene(EM)
    signal = slew(scene, math.pi / 4, 4.0)
    choice = choose_fidelity(scene, signal, 8.0, 0.05)
    check = check_fidelity(choice, signal, 8.0, method="adams")
    assert check.within_tolerance
    assert 0.5 * choice.estimated_error <= check.tip_difference <= 2.0 * choice.estimated_error
    assert check.higher.model.modes == choice.scene.model.modes + 1 and check.higher.model.inductance
    json.dumps(check.to_dict())


def test_resolve_fidelity_and_next_higher():
    fixed = load_scene(EM)
    signal = slew(fixed, math.pi / 4, 4.0)
    assert resolve_fidelity(fixed, signal, 8.0) == (fixed, None)
    scene, choice = resolve_fidelity(fixed.replace("model.fidelity", "auto"), signal, 8.0)
    assert choice.tolerance == DEFAULT_TOLERANCE and scene is choice.scene and not scene.model.auto
    assert "estimated tip error" in choice.summary
    json.dumps(choice.to_dict())
    assert simulate(scene, signal, 0.05).success
    top = next_higher(fixed.with_model(modes=8, shortening="exact"))
    assert (top.model.modes, top.model.shortening) == (8, "exact")
    low = next_higher(fixed.with_model(modes=2, shortening="none", inductance=False))
    assert (low.model.modes, low.model.shortening, low.model.inductance) == (3, "quartic", True)


def test_attachment_angle_rules_out_the_linearised_model():
    """At 1 %: the cantilever's gentle slew is LIN0 (constant mass matrix, the cheapest flexible model); at an
    attachment angle of 45 deg the hub rate pushes the inclined arm sideways (-Omega^2 R_H sin(eta) m), a force
    LIN0 drops: about 2 % of the peak tip deflection, so LIN keeps it."""
    straight, inclined = load_scene(EM), load_scene("em-cantilever-eta45")
    choices = [choose_fidelity(s, slew(s, math.pi / 4, 4.0), 8.0, 0.01) for s in (straight, inclined)]
    assert [c.scene.model.level for c in choices] == ["LIN0", "LIN"]
    assert "LIN0 0.02" in choices[1].reasons[-1]                  # its estimated error against NLX
