"""``--robust`` bands (ocp.robust.parse_robust): absolute (lo, hi) per dotted field, and every refusal naming it."""


import pytest

from model.analysis import describe
from model.errors import InputError
from model.scene import load_scene
from ocp.robust import ALIASES, PHYSICAL_FIELDS, parse_robust

KE = load_scene("em-Ke0.2")            # voltage drive, K_e = 0.2, no payload, hub radius 0.05 m
CLAMPED = load_scene("em-cantilever")  # the same arm, K_e = inf
TORQUE = load_scene("jsv-1m")          # torque drive
LAB = load_scene("lab-link")           # hub radius 0


def test_relative_band_is_symmetric_about_the_nominal():
    band = parse_robust("EI=0.2", KE)
    assert list(band) == ["arm.EI"]
    lo, hi = band["arm.EI"]
    # 75 x 0.8 and 75 x 1.2 in floating point: exact to one rounding
    assert lo == pytest.approx(60.0, rel=1e-15) and hi == pytest.approx(90.0, rel=1e-15)


def test_factor_range_of_ei_is_the_first_frequency_plus_minus_20_percent():
    """EI = 0.64:1.44: the hub-locked frequencies scale as sqrt(EI) at fixed K_e = K_t l / EI (a dimensionless
    root, so P_n stays), so the band's ends ring at 0.8 and 1.2 x the nominal f1; to 1e-9 relative (the mode
    search's root finding is converged far below that)."""
    lo, hi = parse_robust("EI=0.64:1.44", KE)["arm.EI"]
    assert (lo, hi) == pytest.approx((0.64 * 75.0, 1.44 * 75.0), rel=1e-15)
    f1 = [describe(KE.replace("arm.EI", v))["modes"][0]["omega_rad_s"] for v in (lo, 75.0, hi)]
    assert f1[0] / f1[1] == pytest.approx(0.8, rel=1e-9) and f1[2] / f1[1] == pytest.approx(1.2, rel=1e-9)


def test_several_fields_aliases_and_dotted_names_in_the_order_given():
    band = parse_robust(" K_e = 0.3 , rho=0.9:1.1,motor.R_a=0.1,B=0.5", KE)
    assert list(band) == ["root.K_e", "arm.rho", "motor.R_a", "motor.B"]
    assert band["root.K_e"] == pytest.approx((0.14, 0.26), rel=1e-15)
    assert band["arm.rho"] == pytest.approx((1.35 * 0.9, 1.35 * 1.1), rel=1e-15)
    assert band["motor.R_a"] == pytest.approx((1.125, 1.375), rel=1e-15)
    assert band["motor.B"] == pytest.approx((0.00335, 0.01005), rel=1e-15)
    assert set(ALIASES.values()) <= set(PHYSICAL_FIELDS)


@pytest.mark.parametrize("text, expected", [
    ("payload.mass=0.1", (0.0, 0.1)),            # nominal 0: REL is the absolute upper end [kg]
    ("payload.mass=0.05:0.1", (0.05, 0.1)),      # nominal 0: LO:HI absolute
    ("payload.mass=0:0.1", (0.0, 0.1)),
    ("payload.inertia=2", (0.0, 2.0)),           # absolute: 2 kg m^2 is within 1e3 m_A l^2, REL < 1 is not needed
    ("hub.extra_inertia=1e-3", (0.0, 1e-3)),
])
def test_a_zero_nominal_takes_absolute_values(text, expected):
    assert list(parse_robust(text, KE).values()) == [expected]


def test_fields_that_act_on_each_drive_are_accepted():
    assert parse_robust("motor.B=0.5", LAB)["motor.B"] == pytest.approx((0.0075, 0.0225), rel=1e-15)
    assert parse_robust("hub.mass=0.1,EI=0.1,payload.mass=1", TORQUE)["payload.mass"] == (0.0, 1.0)
    assert parse_robust("L_a=0.5", KE)["motor.L_a"] == pytest.approx((0.0013, 0.0039), rel=1e-15)


@pytest.mark.parametrize("scene, text, reason", [
    (KE, "foo=0.1", "foo is not a scene field a robust slew can vary"),
    (KE, "arm.E=0.1", "arm.E is not a scene field"),
    (KE, "drive.kind=0.1", "drive.kind is not a scene field"),
    (KE, "arm.length=0.1", "arm.length is not a scene field"),
    (KE, "mass=0.1", "mass is not a scene field"),            # ambiguous: hub or payload
    (KE, "EI=abc", "arm.EI: 'abc' in 'EI=abc' is not a number"),
    (KE, "EI=nan", "arm.EI: 'nan' in 'EI=nan' must be finite"),
    (KE, "EI=inf", "must be finite"),
    (KE, "EI=0.1:inf", "must be finite"),
    (KE, "EI=0", "REL needs 0 < REL < 1, got 0"),
    (KE, "EI=1", "REL needs 0 < REL < 1, got 1"),
    (KE, "EI=-0.1", "REL needs 0 < REL < 1"),
    (KE, "EI=1.2:1.1", "LO:HI needs 0 < LO < HI, got 1.2:1.1"),
    (KE, "EI=0:1.2", "LO:HI needs 0 < LO < HI"),
    (KE, "EI=1:1", "LO:HI needs 0 < LO < HI"),
    (KE, "EI=0.5:1e30", "arm.EI = 7.5e+31: is out of any physical range"),
    (KE, "EI=0.1:0.2:0.3", "'0.2:0.3' in 'EI=0.1:0.2:0.3' is not a number"),
    (KE, "EI=", "'EI=' is not FIELD=REL or FIELD=LO:HI"),
    (KE, "=0.1", "'=0.1' is not FIELD=REL"),
    (KE, "EI", "'EI' is not FIELD=REL"),
    (KE, "EI=0.1,,rho=0.1", "'' is not FIELD=REL"),
    (KE, "", "empty"),
    (KE, "EI=0.1,arm.EI=0.2", "arm.EI is given twice"),
    (KE, "payload.mass=-1", "payload.mass is 0 at nominal, so -1 is an absolute upper end [SI units]: need > 0"),
    (KE, "payload.mass=0.2:0.1", "payload.mass is 0 at nominal, so LO:HI is an absolute range"),
    (KE, "payload.mass=-0.1:0.1", "need 0 <= LO < HI"),
    (KE, "payload.mass=1e9", "payload.mass = 1000000000.0: is 7.41e+08 arm masses"),
    (KE, "root.K_e=1e-6:1", "root.K_e = 2e-07: is outside the supported physical range"),
    (CLAMPED, "root.K_e=0.1", "a clamped root has no stiffness to vary: set root.K_e first"),
    (CLAMPED, "K_e=0.5:2", "a clamped root has no stiffness to vary"),
    (TORQUE, "R_a=0.1", "motor.R_a has no effect on a torque drive"),
    (TORQUE, "motor.K_m=0.1", "motor.K_m has no effect on a torque drive"),
    (TORQUE, "K_b=0.1", "motor.K_b has no effect on a torque drive"),
    (TORQUE, "L_a=0.1", "motor.L_a has no effect on a torque drive"),
    (KE.with_model(inductance=False), "L_a=0.1", "motor.L_a has no effect with model.inductance = false"),
    (KE.with_model(rigid=True), "EI=0.1", "arm.EI has no effect on a rigid model"),
    (KE.with_model(rigid=True), "K_e=0.1", "root.K_e has no effect on a rigid model"),
    (LAB, "hub.mass=0.1", "hub.mass has no effect on a hub of radius 0"),
    (KE.replace("drive.kind", "angle"), "B=0.1", "motor.B has no effect under a prescribed hub angle"),
])
def test_refusals_name_the_field_in_one_line(scene, text, reason):
    with pytest.raises(InputError) as err:
        parse_robust(text, scene)
    message = str(err.value)
    shown = text if text.strip() else repr(text)
    assert message.startswith(f"--robust = {shown}: ") and reason in message, message
    assert "\n" not in message


@pytest.mark.slow
def test_samples_of_several_fields_leave_no_gap_in_the_first_frequency():
    """Axes and corners of EI +-20 %, payload.mass 0..0.1 kg, root.K_e +-30 % leave f1 between x 0.77 and x 0.86
    unsampled (measured: the worst of 200 random points of the old sampling sat there); with the interior fill
    (``ocp.slew_setup.frequency_fill``) neighbouring samples differ by at most 1.1 x ROBUST_FREQUENCY_STEP in f1
    (the fill is placed by interpolation on 9 diagonal points: 1.32 % measured against 1.25 %), every sample lies
    in the band, and the nominal comes first. f1 from ``drive_modes``, computed here again for every sample."""
    import numpy as np

    from model.analysis import drive_modes
    from model.dynamics import build_model
    from ocp.slew_setup import ROBUST_FREQUENCY_STEP, robust_band, sample_scenes
    band = robust_band(KE, {"arm.EI": 0.2, "payload.mass": 0.1, "root.K_e": 0.3})
    samples = sample_scenes(KE, band)
    assert samples[0] is KE
    for s in samples:
        for name, (lo, hi) in band.items():
            value = getattr(getattr(s, name.partition(".")[0]), name.partition(".")[2])
            assert lo - 1e-12 <= value <= hi + 1e-12, (name, value)
    f1 = np.sort([drive_modes(build_model(s)).natural_frequency_hz[0] for s in samples])
    assert np.max(np.diff(np.log(f1))) <= 1.1 * ROBUST_FREQUENCY_STEP
