"""Acceptance tests of the equations of motion (spec §4, §6.4, §7, §8, §9).

Every test checks one physical fact against a reference computed *independently* here: the one-mode
β/γ form of §7.4 with our own quadrature, the Southwell stiffening integral, the rigid inverse
dynamics of §9, exact conservation laws and exact limits. No coefficient table of the model is used.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from model.dynamics import build_model
from model.modes import mode_set
from model.scene import load_scene, scene_from_dict
from model.simulate import DriveSignal, simulate

LEVELS = {"RIGID": dict(rigid=True), "LIN0": dict(shortening="none", linearized=True),
          "LIN": dict(shortening="none"), "NL4": dict(shortening="quartic"), "NLX": dict(shortening="exact")}

# ----------------------------------------------------------------------------- independent helpers


def gauss(n: int):
    """n-point Gauss-Legendre rule on [0, 1] (numpy, not the model's tables)."""
    x, w = np.polynomial.legendre.leggauss(n)
    return (x + 1) / 2, w / 2


def torque_scene(name: str, **model):
    """A preset turned into a torque-driven scene (the motor then only contributes its friction B)."""
    return load_scene(name).replace("drive.kind", "torque").with_model(**model)


def one_mode_coefficients(scene, n: int = 120):
    """β1..β13 of §7.2 and the γ remainders of §7.4 for a single mode, from the mode shape only.

    Outer integrals: n-point Gauss. g2(ζ) = ∫_0^ζ φ'², g4(ζ) = ∫_0^ζ φ'⁴ at the outer nodes: the same
    n-point rule mapped to [0, ζ_k] (nested rule). For mode 1 (P ≈ 1.9) n = 120 is exact to round-off.
    The hub term uses I_H itself, a1 r²/2 = I_H/(m_A l²) for the disk hub (+ rotor inertia).
    """
    arm, hub, pay, root = scene.arm, scene.hub, scene.payload, scene.root
    l, mA = arm.length, arm.rho * arm.length
    a2, a3 = pay.mass / mA, pay.inertia / (mA * l * l)
    r, c, s = hub.radius / l, math.cos(root.eta), math.sin(root.eta)
    ms = mode_set(1, root.K_e, a2, a3)
    z, w = gauss(n)
    phi, dphi, ddphi = (ms.shape(z, k)[:, 0] for k in range(3))
    dphi_in = ms.shape((z[:, None] * z[None, :]).ravel(), 1)[:, 0].reshape(n, n)
    g2, g4 = z * (dphi_in**2 @ w), z * (dphi_in**4 @ w)
    phi1, dphi1, dphi0 = ms.shape(1.0)[0, 0], ms.shape(1.0, 1)[0, 0], ms.shape(0.0, 1)[0, 0]
    g21, g41 = w @ dphi**2, w @ dphi**4
    d = z + r * c

    def I(f):
        return w @ f

    B = {1: 1 / 3 + r * r + r * c + a2 * (1 + r * r + 2 * r * c) + hub.inertia / (mA * l * l) + a3,
         2: I(phi**2) + a2 * phi1**2 + a3 * dphi1**2,
         3: I(ddphi**2) + (0.0 if root.clamped else root.K_e * dphi0**2),
         4: I(phi**2) - I(d * g2) + a2 * (phi1**2 - (1 + r * c) * g21),
         5: 0.25 * (I(g2**2) - I(d * g4) + a2 * (g21**2 - (1 + r * c) * g41)),
         6: 2 * I(d * phi) + 2 * a2 * (1 + r * c) * phi1 + 2 * a3 * dphi1,
         7: I(phi * g2) + a2 * phi1 * g21 + a3 * dphi1**3,
         8: I(g2**2) + a2 * g21**2 + a3 * dphi1**4,
         9: I(dphi**2 * ddphi**2),
         10: 0.75 * (I(phi * g4) + a2 * phi1 * g41 + a3 * dphi1**5),
         11: -2 * r * s * (I(g2) + a2 * g21),
         12: -r * s * (I(g4) + a2 * g41),
         13: -2 * r * s * (I(phi) + a2 * phi1)}
    gam = {"th6": (I(g2 * g4) + a2 * g21 * g41) / 8, "th8": (I(g4**2) + a2 * g41**2) / 64,
           "q4": I(g2 * g4) + a2 * g21 * g41, "q6": (I(g4**2) + a2 * g41**2) / 4}
    B["4LIN"] = I(phi**2) + a2 * phi1**2
    extra = {"a3": a3, "dphi1": dphi1, "beta": arm.EI / (arm.rho * l**4), "scale": mA * l * l / 2}
    return B, gam, extra


def one_mode_reference(scene, level: str, with_gamma: bool = True) -> ca.Function:
    """Accelerations, energy and angular momentum of the one-mode Lagrangian of §7.4 (NL4), of its
    LIN reduction (§7.2 last paragraph) or of LIN0, derived here by Euler-Lagrange on casadi symbols:
    (x=[θ,q,θ̇,q̇], T_m) -> ([θ̈, q̈], E, H)."""
    B, G, X = one_mode_coefficients(scene)
    a3, p1, beta, sc = X["a3"], X["dphi1"], X["beta"], X["scale"]
    q, thd, qd = ca.SX.sym("q"), ca.SX.sym("thd"), ca.SX.sym("qd")
    th, Tm = ca.SX.sym("th"), ca.SX.sym("T")
    g = 1.0 if with_gamma else 0.0
    if level == "NL4":   # 𝒥⁰, 𝒢⁰, 𝓜⁰ without the a3 parts, plus the exact payload-rotation term
        J = B[1] - a3 + B[13] * q + B[4] * q**2 + B[5] * q**4 + g * (G["th6"] * q**6 + G["th8"] * q**8)
        Gc = ((B[6] - 2 * a3 * p1) + B[11] * q + (B[7] - a3 * p1**3) * q**2 + B[12] * q**3
              + (B[10] - 0.75 * a3 * p1**5) * q**4)
        Mq = (B[2] - a3 * p1**2) + (B[8] - a3 * p1**4) * q**2 + g * (G["q4"] * q**4 + G["q6"] * q**6)
        T = J * thd**2 + Gc * thd * qd + Mq * qd**2 + a3 * (thd + p1 * qd / ca.sqrt(1 - p1**2 * q**2)) ** 2
        U = beta * (B[3] * q**2 + B[9] * q**4)
    elif level == "LIN":  # β5 = β7..β12 = 0, β4 -> β4^LIN, linear payload rotation (a3 stays in β1, β2, β6)
        T = (B[1] + B[13] * q + B["4LIN"] * q**2) * thd**2 + B[6] * thd * qd + B[2] * qd**2
        U = beta * B[3] * q**2
    elif level == "LIN0":  # constant mass matrix [[2β1, β6], [β6, 2β2]] (m_A l²/2)
        T = B[1] * thd**2 + B[6] * thd * qd + B[2] * qd**2
        U = beta * B[3] * q**2
    else:
        raise ValueError(level)
    T, U = sc * T, sc * U
    L = T - U
    x, xd = ca.vertcat(th, q), ca.vertcat(thd, qd)
    M = ca.hessian(L, xd)[0]
    b = ca.gradient(L, x) - ca.jacobian(ca.gradient(L, xd), x) @ xd
    xdd = ca.solve(M, b + ca.vertcat(Tm - scene.motor.B * thd, 0))
    return ca.Function("ref", [ca.vertcat(th, q, thd, qd), Tm], [xdd, T + U, ca.gradient(L, thd)])


def cycloid(theta_T: float, T_f: float, t):
    """Cycloidal rest-to-rest profile of §9: θ, θ̇, θ̈, θ⃛ (θ = θ_T, rest, for t > T_f)."""
    t = np.asarray(t, dtype=float)
    tau, w = np.clip(t / T_f, 0.0, 1.0), 2 * math.pi
    inside = (t >= 0) & (t <= T_f)
    th = theta_T * (tau - np.sin(w * tau) / w)
    thd = theta_T / T_f * (1 - np.cos(w * tau)) * inside
    thdd = w * theta_T / T_f**2 * np.sin(w * tau) * inside
    thddd = w * w * theta_T / T_f**3 * np.cos(w * tau) * inside
    return th, thd, thdd, thddd


def designed_voltage(scene, theta_T: float, T_f: float, dt: float = 1e-3, L_a: float | None = None) -> DriveSignal:
    """Rigid inverse-dynamics voltage of §9, sampled every dt, with its jump to 0 at T_f (a repeated time):
    V = R_a J θ̈/K_m + (R_a B/K_m + K_b) θ̇ + L_a (J θ⃛ + B θ̈)/K_m (direct drive)."""
    mo = scene.motor
    assert mo.gear_ratio == 1 and mo.efficiency == 1, "the §9 formulas are for a direct drive"
    L_a = mo.L_a if L_a is None else L_a
    J = scene.inertia_total
    t = np.linspace(0.0, T_f, int(round(T_f / dt)) + 1)
    _, thd, thdd, thddd = cycloid(theta_T, T_f, t)
    V = (mo.R_a * J * thdd / mo.K_m + (mo.R_a * mo.B / mo.K_m + mo.K_b) * thd
         + L_a * (J * thddd + mo.B * thdd) / mo.K_m)
    return DriveSignal(np.r_[t, T_f], np.r_[V, 0.0], names=("voltage",))


def designed_torque(scene, theta_T: float, T_f: float, dt: float = 1e-3) -> DriveSignal:
    """T_des = J_tot θ̈ + B θ̇ (§9); zero after T_f (continuous there for the cycloid)."""
    t = np.linspace(0.0, T_f, int(round(T_f / dt)) + 1)
    _, thd, thdd, _ = cycloid(theta_T, T_f, t)
    return DriveSignal(t, scene.inertia_total * thdd + scene.motor.B * thd, names=("torque",))


def state_jacobian(model, u) -> np.ndarray:
    """∂(ode)/∂x at the undeformed rest state x = 0, input u (casadi AD of the model's ode Function)."""
    x = ca.SX.sym("x", model.nx)
    f = ca.Function("A", [x], [ca.jacobian(model.ode(x, ca.DM(u), model.p), x)])
    return np.array(f(np.zeros(model.nx)))


def random_states(rng, n_modes: int, count: int, q_max: float):
    """Random [θ, q, θ̇, q̇]: |θ| ≤ 3, |q_i| ≤ q_max/i (tip slopes stay < 0.5), |θ̇| ≤ 3, |q̇_i| ≤ 50 q_max/i."""
    out = []
    for _ in range(count):
        k = np.arange(1, n_modes + 1)
        out.append(np.r_[rng.uniform(-3, 3), rng.uniform(-q_max, q_max, n_modes) / k,
                         rng.uniform(-3, 3), rng.uniform(-50 * q_max, 50 * q_max, n_modes) / k])
    return out


# ----------------------------------------------------------------------------- 1. one-mode β/γ form

ONE_MODE_SCENES = {
    "clamped-eta0": lambda **m: torque_scene("jsv-1m", **m),
    "Ke0.2-eta45-RH": lambda **m: torque_scene("em-Ke0.2-eta45", **m),
    "payload-M-JM": lambda **m: torque_scene("em-payload", **m),
    "payload-Ke5-eta30": lambda **m: torque_scene("em-payload", **m).replace("root.K_e", 5.0)
    .replace("root.attachment_deg", 30.0),
}


@pytest.mark.parametrize("level", ["NL4", "LIN", "LIN0"])
@pytest.mark.parametrize("case", list(ONE_MODE_SCENES))
def test_one_mode_equations_equal_the_beta_gamma_form(case, level):
    """Physical fact: with one mode, the AD equations of motion ARE the complete one-mode Lagrangian
    of §7.4 (β's of §7.2 + γ remainders, exact payload rotation), or its LIN / LIN0 reductions.

    Tolerance 1e-9 relative: both sides are exact for the same Lagrangian, and the model's 16-point
    rule and spectral shortening matrix are exact to ~1e-13 for mode 1 (observed ≤ 3e-13); a wrong
    β (e.g. the printed β₃ or β₁₀ of the paper, errata E16/E20) changes the accelerations by > 1e-4.
    """
    scene = ONE_MODE_SCENES[case](modes=1, **LEVELS[level])
    model = build_model(scene)
    ref = one_mode_reference(scene, level)
    i_E, i_H = model.output_index("energy"), model.output_index("angular_momentum")
    rng = np.random.default_rng(7)
    for x in random_states(rng, 1, 8, q_max=0.08):
        Tm = rng.uniform(-3, 3)
        got = np.array(model.ode(x, Tm, model.p)).ravel()
        np.testing.assert_allclose(got[:2], x[2:], rtol=0, atol=0)            # kinematic rows
        want, E, H = (np.array(v).ravel() for v in ref(x, Tm))
        np.testing.assert_allclose(got[2:], want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
        y = np.array(model.output(x, Tm, model.p)).ravel()
        assert y[i_E] == pytest.approx(E[0], rel=1e-10)
        assert y[i_H] == pytest.approx(H[0], rel=1e-10, abs=1e-10 * abs(E[0]))


def test_one_mode_check_resolves_the_gamma_remainders():
    """The comparison above is sharp: at |q| ~ 0.08 the papers' truncated Lagrangian (γ = 0, relative
    order q⁴ ~ 4e-5) already differs from the model by far more than the 1e-9 tolerance."""
    scene = torque_scene("em-payload", modes=1, shortening="quartic")
    model = build_model(scene)
    truncated = one_mode_reference(scene, "NL4", with_gamma=False)
    x = np.array([0.2, 0.08, 1.5, 3.0])
    got = np.array(model.ode(x, 0.5, model.p)).ravel()[2:]
    want = np.array(truncated(x, 0.5)[0]).ravel()
    assert np.max(np.abs(got - want) / np.abs(want)) > 1e-6


def _nl4_nlx_gap(scene, scale: float) -> float:
    """Relative NL4-NLX acceleration difference at a flexed, moving state with q, q̇ scaled by `scale`."""
    nl4, nlx = (build_model(scene.with_model(shortening=s)) for s in ("quartic", "exact"))
    x = np.array([0.3, 0.06, -0.01, 0.004, 0.8, 1.2, -0.3, 0.1]) * np.r_[1, [scale] * 3, 1, [scale] * 3]
    a, b = (np.array(m.ode(x, 0.0, m.p)).ravel()[4:] for m in (nl4, nlx))
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def test_nl4_and_nlx_agree_to_fourth_order_for_a_clamped_root():
    """NL4 is NLX truncated after 4th order (§4, §6.4): for a clamped root (payload, η = 30°, R_H > 0)
    the acceleration difference is relative O(q⁴), so halving q and q̇ divides it by ~16 (13..19
    accepted: the q⁶ terms still shift the ratio by ~10 % at |q| ~ 0.015; observed 14.3)."""
    sc = torque_scene("em-payload", modes=3).replace("root.attachment_deg", 30.0)
    ratio = _nl4_nlx_gap(sc, 0.5) / _nl4_nlx_gap(sc, 0.25)
    assert 13 < ratio < 19


def test_nlx_root_spring_differs_from_nl4_at_second_relative_order():
    """With a root spring the two differ already at relative O(q²): NLX uses ½K_t asin²(v_s(0)), NL4 the
    papers' ½K_t v_s(0)² (§4 table, A5), a difference K_t v_s(0)⁴/6 in the energy. (So §4's "identical to
    NL4 through 4th order" holds for the arm, not for the root spring.) Halving q divides the gap by ~4."""
    sc = torque_scene("em-Ke0.2-eta45", modes=3)
    ratio = _nl4_nlx_gap(sc, 0.25) / _nl4_nlx_gap(sc, 0.125)
    assert 3.5 < ratio < 5


# ----------------------------------------------------------------------------- 8. mass matrix, hub locked

@pytest.mark.parametrize("level", ["LIN", "NL4", "NLX"])
@pytest.mark.parametrize("name", ["jsv-1m", "em-Ke0.2-eta45", "em-payload"])
def test_mass_matrix_is_spd_and_is_the_one_the_ode_inverts(name, level):
    """Physical fact: T = ½ ẋᵀM(x)ẋ with M symmetric positive definite (§6.3), and the ode solves
    M ẍ = b + Q with that same M, so ∂ẍ/∂T_m = M⁻¹ e_θ. M is taken as the Hessian of the model's
    `energy` output wrt the velocities (U does not depend on them). At q = 0 it is `linearization` M0.
    Tolerances: all are exact algebra in double precision (1e-10 relative)."""
    scene = torque_scene(name, modes=3, **LEVELS[level])
    model = build_model(scene)
    N = 3
    x = ca.SX.sym("x", model.nx)
    E = model.output(x, 0.0, model.p)[model.output_index("energy")]
    vel = ca.vertcat(x[N + 1:2 * N + 2])
    Mfun = ca.Function("M", [x], [ca.hessian(E, vel)[0]])
    Tm = ca.SX.sym("T")
    dacc = ca.Function("dacc", [x], [ca.jacobian(model.ode(x, Tm, model.p)[N + 1:], Tm)])
    rng = np.random.default_rng(3)
    for xv in random_states(rng, N, 6, q_max=0.06):
        M = np.array(Mfun(xv))
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 0
        np.testing.assert_allclose(np.array(dacc(xv)).ravel(), np.linalg.solve(M, np.eye(N + 1)[0]),
                                   rtol=1e-10, atol=1e-10 * np.abs(np.linalg.inv(M)).max())
    M0 = np.array(model.linearization(model.p)[0])
    np.testing.assert_allclose(np.array(Mfun(np.zeros(model.nx))), M0, rtol=1e-12, atol=1e-14)
    assert np.linalg.eigvalsh(M0).min() > 0
    # the implicit form the collocation uses (Model.mechanics): the same M, and M xdd = f for the ode's xdd
    u = np.array([0.3])
    for xv in random_states(rng, N, 4, q_max=0.06):
        Mm, f = (np.array(a) for a in model.mechanics(xv, u, model.p))
        np.testing.assert_allclose(Mm, np.array(Mfun(xv)), rtol=1e-10, atol=1e-12 * np.abs(Mm).max())
        xdd = np.array(model.ode(xv, u, model.p)).ravel()[N + 1:2 * N + 2]
        np.testing.assert_allclose(Mm @ xdd, f.ravel(), rtol=1e-10, atol=1e-10 * np.abs(f).max())


@pytest.mark.parametrize("level", ["LIN0", "LIN", "NL4", "NLX"])
@pytest.mark.parametrize("name", ["jsv-1m", "em-Ke0.2-eta45", "em-payload"])
def test_hub_locked_free_vibration_frequencies(name, level):
    """Physical fact (§6.4): with the hub locked (angle drive, θ constant) small free vibrations are at
    ω_i = P_i² √β for every mode, since the assumed modes are the hub-locked eigenmodes. The ode's
    Jacobian at rest has eigenvalues ±iω_i. Tolerance 1e-8 relative: only the model's quadrature of
    the orthogonality integrals (exact to ~1e-12 at n_g ≥ 2P_6 + 8) separates the two."""
    scene = load_scene(name).replace("drive.kind", "angle").with_model(modes=6, **LEVELS[level])
    model = build_model(scene)
    A = state_jacobian(model, [0.7, 0.0, 0.0])
    lam = np.linalg.eigvals(A)
    arm = scene.arm
    omega = model.modes.P**2 * math.sqrt(arm.EI / (arm.rho * arm.length**4))
    np.testing.assert_allclose(np.abs(lam.real), 0, atol=1e-8 * omega.max())
    np.testing.assert_allclose(np.sort(np.abs(lam.imag))[::2], omega, rtol=1e-8)
    np.testing.assert_allclose(np.sort(np.abs(lam.imag))[1::2], omega, rtol=1e-8)
    if name == "jsv-1m":   # clamped-free P_i (independent literature values)
        np.testing.assert_allclose(model.modes.P[:3], [1.875104068711961, 4.694091132974175, 7.854757438237613],
                                   rtol=1e-10)


# ----------------------------------------------------------------------------- 3. geometric stiffening

def southwell_matrix(n_modes: int, r: float) -> np.ndarray:
    """S_ij = ∫₀¹ F(ζ) φ_i' φ_j' dζ with F = (1-ζ²)/2 + r(1-ζ) (§6.4), clamped root, no payload
    (∫φ_iφ_j = δ_ij). Our own 200-point Gauss rule."""
    ms = mode_set(n_modes, math.inf)
    z, w = gauss(200)
    F = (1 - z**2) / 2 + r * (1 - z)
    d = ms.shape(z, 1)
    return (d * (w * F)[:, None]).T @ d


def spinning_scene(level: str, N: int, R_H: float = 0.0):
    """JSV arm (1 m), clamped, η = 0, no payload, hub radius R_H, hub angle prescribed."""
    return scene_from_dict({"arm": {"length": 1.0, "rho": 4.015, "EI": 756.0}, "hub": {"radius": R_H},
                            "drive": {"kind": "angle"}, "model": {"modes": N, **LEVELS[level]}})


def test_southwell_coefficient_value():
    """The in-plane Southwell coefficient of mode 1 at r = 0 is ≈ 1.193 (§4, §6.4); 1e-3 absolute."""
    assert southwell_matrix(1, 0.0)[0, 0] == pytest.approx(1.193, abs=1e-3)


@pytest.mark.parametrize("R_H", [0.0, 0.2])
@pytest.mark.parametrize("N", [1, 3])
@pytest.mark.parametrize("level", ["LIN", "NL4", "NLX"])
def test_geometric_stiffening_at_constant_hub_speed(level, N, R_H):
    """Physical fact: spinning at constant Ω stiffens the shortening arm (Southwell,
    ω² = ω₀² + (S-1)Ω²) and softens the non-shortening LIN arm (ω² = ω₀² - Ω²), from the Jacobian of
    the ode about q = 0 under a prescribed hub speed (θ̇ = Ω, θ̈ = 0).

    One mode: these relations are exact for the linearised equations (K = ββ₃ - β₄Ω²), so 1e-9
    relative on ω². N modes: the full matrix β diag(P⁴) + Ω²(S - I) (S from southwell_matrix) is exact,
    so its eigenvalues match to 1e-9; the one-mode formula for ω₁ then holds up to the O(Ω⁴) coupling
    with the higher modes, bounded by twice its second-order perturbation estimate.
    """
    scene = spinning_scene(level, N, R_H)
    model = build_model(scene)
    r = R_H / scene.arm.length
    beta = scene.arm.EI / (scene.arm.rho * scene.arm.length**4)
    w0 = model.modes.P**2 * math.sqrt(beta)
    S = southwell_matrix(N, r) if level != "LIN" else np.zeros((N, N))
    for frac in (0.05, 0.1, 0.2):
        Om = frac * w0[0]
        A = state_jacobian(model, [0.0, Om, 0.0])
        assert np.allclose(A[:N, :N], 0) and np.allclose(A[:N, N:], np.eye(N))
        # no gyroscopic (q̇) coupling at q = 0 for η = 0 under a prescribed hub (β₁₁ ∝ sin η)
        np.testing.assert_allclose(A[N:, N:], 0, atol=1e-10 * w0[0])
        w2 = np.sort(np.linalg.eigvals(-A[N:, :N]).real)
        exact = np.sort(np.linalg.eigvalsh(np.diag(w0**2) + Om**2 * (S - np.eye(N))))
        np.testing.assert_allclose(w2, exact, rtol=1e-9)
        if level == "LIN":      # exact for every mode (no payload rotary inertia)
            np.testing.assert_allclose(w2, w0**2 - Om**2, rtol=1e-9)
        else:
            formula = w0[0] ** 2 + (S[0, 0] - 1) * Om**2
            # second-order perturbation shift from the higher modes, Σ_j (Ω² S_1j)² / (ω_j² - ω₁²), ×2
            shift = sum((Om**2 * S[0, j]) ** 2 / (w0[j] ** 2 - w0[0] ** 2) for j in range(1, N))
            assert abs(w2[0] - formula) <= 2 * shift + 1e-9 * w0[0] ** 2
            assert w2[0] > w0[0] ** 2            # stiffening, not softening


# ----------------------------------------------------------------------------- 2. conservation

CONSERVATION = [(lvl, N) for N in (1, 3, 6) for lvl in ("LIN0", "LIN", "NL4", "NLX")]


def _conservation_param(lvl, N):
    slow = N == 6    # NL4/NLX ~1 min each, LIN/LIN0 ~5 s with the current integrator setup
    return pytest.param(lvl, N, id=f"{lvl}-N{N}", marks=[pytest.mark.slow] if slow else [])


@pytest.mark.parametrize("level,N", [_conservation_param(*c) for c in CONSERVATION])
def test_unforced_motion_conserves_energy_and_angular_momentum(level, N):
    """Physical fact (§6.4): with zero torque and B = 0 the Lagrangian system is conservative and θ is
    cyclic, so E = T + U and H = ∂L/∂θ̇ are constant. JSV 3 m arm (slow modes: cheap to integrate),
    deflected (q₁ = 0.01, i.e. 6 cm tip) with a hub rate of 0.3 rad/s, 10 s, rtol 1e-12.

    Tolerance: relative drift of E below 1e-7 and of H below 1e-8. With CVODES (BDF) at rtol 1e-12 the
    observed drifts are ≤ 2e-9 (E) and ≤ 3e-11 (H); a non-conservative term (a wrong Coriolis sign or
    a non-symmetric M) drifts at the 1e-2..1e-4 level. Note: BDF is numerically dissipative for the
    highest modes; deflecting all six modes initially gives a 1.6e-7 drift at rtol 1e-12 (2.6e-11 with
    scipy DOP853 on the same ode), an integrator effect, so the exact model property is checked
    integrator-free in test_energy_and_momentum_balance_is_exact_at_random_states.
    """
    scene = torque_scene("jsv-3m", modes=N, **LEVELS[level])
    assert scene.motor.B == 0
    model = build_model(scene)
    x0 = model.rest_state()
    x0[1:min(N, 2) + 1] = [0.01, -0.002][:N]       # modes 1 and 2 deflected, the others excited by coupling
    x0[N + 1] = 0.3
    x0[N + 2] = 0.02
    tr = simulate(model, DriveSignal([0.0], [0.0], names=("torque",)), 10.0, x0=x0,
                  t_out=np.linspace(0, 10, 201), rtol=1e-12, atol=1e-14)
    assert tr.success, tr.message
    E, H = tr["energy"], tr["angular_momentum"]
    assert abs(H[0]) > 0.1 and E[0] > 0.1
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-7
    assert np.max(np.abs(H - H[0])) / abs(H[0]) < 1e-8
    assert np.ptp(tr["tip_deflection"]) > 0.05          # it really vibrated (not a trivial rest state)


BALANCE_SCENES = ("jsv-3m", "em-Ke0.2-eta45", "em-payload")


@pytest.mark.parametrize("N", [1, 3, 6])
@pytest.mark.parametrize("level", ["LIN0", "LIN", "NL4", "NLX"])
@pytest.mark.parametrize("name", BALANCE_SCENES)
def test_energy_and_momentum_balance_is_exact_at_random_states(name, level, N):
    """Physical fact, integrator-free: along the ode's vector field f, dE/dt = ∇E·f = θ̇ (T_m - B θ̇)
    (the only non-conservative force is the hub torque with friction) and dH/dt = ∇H·f = T_m - B θ̇
    (θ cyclic). Checked at random flexed, moving states with all N modes excited, torque drive,
    B = 0.05 N m s. Tolerance 1e-10 of Σ|∂E/∂x_i f_i| (the size of the cancelling terms): exact
    algebra, round-off only; a missing Coriolis/centrifugal term leaves O(1) of that scale."""
    scene = torque_scene(name, modes=N, **LEVELS[level]).replace("motor.B", 0.05)
    model = build_model(scene)
    x, Tm = ca.SX.sym("x", model.nx), ca.SX.sym("T")
    y = model.output(x, Tm, model.p)
    f = model.ode(x, Tm, model.p)
    E, H = y[model.output_index("energy")], y[model.output_index("angular_momentum")]
    terms = ca.Function("terms", [x, Tm], [ca.gradient(E, x) * f, ca.gradient(H, x) * f])
    rng = np.random.default_rng(11)
    thd_index = N + 1
    for xv in random_states(rng, N, 4, q_max=0.05):
        T = rng.uniform(-2, 2)
        eT, hT = (np.array(v).ravel() for v in terms(xv, T))
        Q = T - 0.05 * xv[thd_index]
        assert abs(eT.sum() - xv[thd_index] * Q) <= 1e-10 * (np.abs(eT).sum() + abs(xv[thd_index] * Q))
        assert abs(hT.sum() - Q) <= 1e-10 * (np.abs(hT).sum() + abs(Q))


# ----------------------------------------------------------------------------- 5. rest angle, power

THETA_T, T_F = math.pi / 4, 4.0   # the electromechanical paper's manoeuvre (§10.2)

REST_CASES = [pytest.param(lvl, N, id=f"{lvl}-N{N}",
                           marks=[pytest.mark.slow] if (N == 3 and lvl in ("NL4", "NLX")) else [])  # ~7-12 s each
              for lvl, N in [("RIGID", 1)] + [(lvl, N) for lvl in ("LIN0", "LIN", "NL4", "NLX") for N in (1, 3)]]


@pytest.mark.parametrize("level,N", REST_CASES)
def test_final_rest_angle_identity(level, N):
    """Physical fact (§9 property 2): θ is cyclic, so dH/dt = K_m i - B θ̇ for every model; with the
    circuit equation, θ + (H + K_m L_a i/R_a)/(B + K_m K_b/R_a) = ∫₀ᵗ V dt/(K_b + R_a B/K_m) at all t,
    and for the rigid inverse-dynamics voltage this equals θ_T for t ≥ T_f (flexibility cannot move
    the final rest angle). em-cantilever (motor with inductance), cycloidal voltage of §9.

    ∫V of the sampled, piecewise linear signal is exact by the trapezoid rule. Tolerances: the identity
    is exact, so only the integration error remains: rtol 1e-10 over 6 s gives ~1e-9 rad (observed
    ≤ 3e-9); we allow 5e-8 rad (θ_T = 0.785). The sampled V matches θ_T to 1e-9 (telescoping sum)."""
    scene = load_scene("em-cantilever").with_model(modes=N, **LEVELS[level])
    mo = scene.motor
    sig = designed_voltage(scene, THETA_T, T_F)
    t_out = np.array([0.0, 1.0, 2.5, T_F, 5.0, 6.0])
    tr = simulate(scene, sig, 6.0, t_out=t_out, rtol=1e-10, atol=1e-12)
    assert tr.success, tr.message
    g = mo.B + mo.K_m * mo.K_b / mo.R_a
    rest = tr["theta"] + (tr["angular_momentum"] + mo.K_m * mo.L_a * tr["current"] / mo.R_a) / g
    tk, vk = sig.t[:-1], sig.values[:-1, 0]             # samples on [0, T_f] (last one the left limit)
    cum = np.r_[0.0, np.cumsum(np.diff(tk) * (vk[1:] + vk[:-1]) / 2)]
    V_int = np.interp(np.minimum(t_out, T_F), tk, cum)  # linear V: exact integral at the sample times
    expected = V_int / (mo.K_b + mo.R_a * mo.B / mo.K_m)
    np.testing.assert_allclose(rest, expected, rtol=0, atol=5e-8)
    assert expected[-1] == pytest.approx(THETA_T, abs=1e-9)
    np.testing.assert_allclose(rest[t_out >= T_F], THETA_T, rtol=0, atol=5e-8)
    if level != "RIGID":   # the identity is not trivial: the hub is still moving after T_f
        assert np.max(np.abs(tr["theta"][t_out >= T_F] - THETA_T)) > 1e-7


@pytest.mark.parametrize("level,N", REST_CASES)
def test_power_balance_with_the_motor(level, N):
    """Physical fact (§6.4, K_m = K_b): d/dt (E + ½ L_a i²) = V i - R_a i² - B θ̇² along any driven
    motion (the coupling terms K_m i θ̇ and K_b θ̇ i cancel). Compared over [0, 2] s and [2, 3.5] s of the
    designed manoeuvre (T_f = 4 s) with the power integrated by the trapezoid rule on a 0.1 ms grid,
    Richardson-extrapolated with the 0.2 ms rule (both grids contain the 1 ms kinks of the input).

    Tolerance: 1e-8 of the gross energy flow ∫(|V i| + R_a i² + B θ̇²) dt: R_a i² and V i nearly cancel,
    so a relative integration error rtol ~ 1e-11 in i gives ~1e-10 of the gross flow (observed ≤ 2e-10);
    quadrature error after extrapolation is < 1e-10. The stored energy change itself is ~1e-2 of the
    gross flow, so a missing or wrong term fails by orders of magnitude."""
    scene = load_scene("em-cantilever").with_model(modes=N, **LEVELS[level])
    mo = scene.motor
    assert mo.K_m == mo.K_b
    sig = designed_voltage(scene, THETA_T, T_F)
    t_end, h = 3.5, 1e-4
    t_out = np.linspace(0.0, t_end, int(round(t_end / h)) + 1)
    tr = simulate(scene, sig, t_end, t_out=t_out, rtol=1e-11, atol=1e-13)
    assert tr.success, tr.message
    i_all, w_all, V_all = tr["current"], tr["theta_dot"], tr["voltage"]
    W_all = tr["energy"] + 0.5 * mo.L_a * i_all**2
    P_all = V_all * i_all - mo.R_a * i_all**2 - mo.B * w_all**2
    for a, b in ((0.0, 2.0), (2.0, 3.5)):          # acceleration phase, then braking (power returned)
        k = (t_out >= a - h / 2) & (t_out <= b + h / 2)
        grid, W, P = t_out[k], W_all[k], P_all[k]
        i, w, V = i_all[k], w_all[k], V_all[k]
        Ih, I2h = np.trapezoid(P, grid), np.trapezoid(P[::2], grid[::2])
        work = Ih + (Ih - I2h) / 3
        gross = np.trapezoid(np.abs(V * i) + mo.R_a * i**2 + mo.B * w**2, grid)
        assert abs((W[-1] - W[0]) - work) < 1e-8 * gross, ((W[-1] - W[0]), work, gross)
        assert abs(W[-1] - W[0]) > 1e-4 * gross      # a real energy change was checked


# ----------------------------------------------------------------------------- 6. rigid design

def test_rigid_model_follows_the_inverse_dynamics_design():
    """Physical fact (§9 property 1): the RIGID model driven by the designed voltage follows θ_des(t)
    and ends at θ_T at rest. Tolerances 1e-6 rad and 1e-6 rad/s at rtol 1e-10: the voltage is sampled
    every 0.5 ms and interpolated linearly (error ~ h²V''/8 ⇒ ~2e-8 rad), the integration ~1e-10."""
    scene = load_scene("em-cantilever").with_model(rigid=True)
    sig = designed_voltage(scene, THETA_T, T_F, dt=5e-4)
    t_out = np.linspace(0, 6.0, 601)
    tr = simulate(scene, sig, 6.0, t_out=t_out, rtol=1e-10, atol=1e-12)
    assert tr.success, tr.message
    th, thd, thdd, _ = cycloid(THETA_T, T_F, t_out)
    np.testing.assert_allclose(tr["theta"], th, rtol=0, atol=1e-6)
    np.testing.assert_allclose(tr["theta_dot"], thd, rtol=0, atol=1e-6)
    mo = scene.motor
    np.testing.assert_allclose(tr["current"], (scene.inertia_total * thdd + mo.B * thd) / mo.K_m,
                               rtol=0, atol=1e-5)
    after = t_out >= T_F
    assert np.max(np.abs(tr["theta"][after] - THETA_T)) < 1e-6
    assert np.max(np.abs(tr["theta_dot"][after])) < 1e-6


def test_rigid_torque_drive_follows_the_design():
    """Same for the JSV torque drive (B = 0): T = J_tot θ̈_des gives θ_des exactly (1e-6 rad)."""
    scene = torque_scene("jsv-1m", rigid=True)
    sig = designed_torque(scene, math.pi / 6, 2.0, dt=5e-4)
    t_out = np.linspace(0, 3.0, 301)
    tr = simulate(scene, sig, 3.0, t_out=t_out, rtol=1e-10, atol=1e-12)
    th, thd, _, _ = cycloid(math.pi / 6, 2.0, t_out)
    np.testing.assert_allclose(tr["theta"], th, rtol=0, atol=1e-6)
    np.testing.assert_allclose(tr["theta_dot"], thd, rtol=0, atol=1e-6)


# ----------------------------------------------------------------------------- 4. limits

def test_inductance_limit():
    """Physical fact: as L_a → 0 the current becomes algebraic (MOTOR-0, §8). L_a = 1e-7 H
    (electrical time constant τ = L_a/R_a = 8e-8 s) vs inductance = false on the same voltage.
    The difference is O(τ): |Δθ| ≲ τ·max|θ̇|·(a few), |Δi| ≲ τ·max|di/dt|; we allow 10× those bounds
    (+1e-9 integration floor) — still ~1e-6 of the signals, so any other mismatch fails."""
    base = load_scene("em-cantilever").with_model(modes=1)
    sig = designed_voltage(base, THETA_T, T_F, dt=1e-2, L_a=0.0)   # continuous V(t) (V(0) = 0); 10 ms
    # samples: each kink of the input restarts the fast electrical transient, so fewer kinks, fewer steps
    t_out = np.linspace(0, 6.0, 601)
    a = simulate(base.with_model(inductance=False), sig, 6.0, t_out=t_out, rtol=1e-10, atol=1e-12)
    b = simulate(base.replace("motor.L_a", 1e-7), sig, 6.0, t_out=t_out, rtol=1e-10, atol=1e-12)
    assert a.success and b.success
    tau = 1e-7 / base.motor.R_a
    didt = np.max(np.abs(np.gradient(a["current"], t_out)))
    np.testing.assert_allclose(b["theta"], a["theta"], rtol=0, atol=10 * tau * np.max(np.abs(a["theta_dot"])) + 1e-9)
    np.testing.assert_allclose(b["theta_dot"], a["theta_dot"], rtol=0, atol=1e-6 * np.max(np.abs(a["theta_dot"])))
    np.testing.assert_allclose(b["current"], a["current"], rtol=0, atol=10 * tau * didt + 1e-9)
    np.testing.assert_allclose(b["tip_deflection"], a["tip_deflection"], rtol=0,
                               atol=1e-5 * np.max(np.abs(a["tip_deflection"])))


@pytest.mark.parametrize("shortening,N", [("none", 3), ("quartic", 1), pytest.param("quartic", 3, marks=pytest.mark.slow)])
def test_stiff_root_spring_limit(shortening, N):
    """Physical fact: a root spring K_e → ∞ is a clamped root (§5.2). K_e = 1e8 vs K_e = inf under the
    same designed voltage: mode shapes and energies differ by O(1/K_e) = 1e-8 relative; allow 1e-6
    relative to the signal scale (100/K_e)."""
    base = load_scene("em-cantilever").with_model(modes=N, shortening=shortening, inductance=False)  # MOTOR-0
    sig = designed_voltage(base, THETA_T, T_F, dt=1e-2)   # both models see the same input: coarse is fine
    t_out = np.linspace(0, 6.0, 121)
    a = simulate(base, sig, 6.0, t_out=t_out, rtol=1e-10, atol=1e-12)
    b = simulate(base.replace("root.K_e", 1e8), sig, 6.0, t_out=t_out, rtol=1e-10, atol=1e-12)
    assert a.success and b.success
    for name in ("theta", "tip_deflection", "current"):
        np.testing.assert_allclose(b[name], a[name], rtol=0, atol=1e-6 * np.max(np.abs(a[name])))


@pytest.mark.parametrize("N", [1, pytest.param(3, marks=pytest.mark.slow)])
def test_rigid_limit_of_a_very_stiff_arm(N):
    """Physical fact: EI → ∞ is the RIGID model. EI scaled by 1e9 (flexible frequencies ×3e4): the hub
    angle and rate match RIGID up to the flexible correction, which scales as 1/EI (~1e-9 relative of
    the nominal ~1e-3 effect); allow 1e-7 rad, 1e-7 rad/s and a tip deflection below 1e-9 m."""
    base = load_scene("em-cantilever")
    sig = designed_voltage(base, THETA_T, T_F, dt=1e-2)   # both models see the same input: coarse is fine
    t_out = np.linspace(0, 6.0, 121)
    rig = simulate(base.with_model(rigid=True), sig, 6.0, t_out=t_out, rtol=1e-10, atol=1e-12)
    flex = simulate(base.with_model(modes=N).replace("arm.EI", 75e9), sig, 6.0, t_out=t_out, rtol=1e-10,
                    atol=1e-12)
    assert rig.success and flex.success
    np.testing.assert_allclose(flex["theta"], rig["theta"], rtol=0, atol=1e-7)
    np.testing.assert_allclose(flex["theta_dot"], rig["theta_dot"], rtol=0, atol=1e-7)
    assert np.max(np.abs(flex["tip_deflection"])) < 1e-9
    # at nominal EI the same input gives a visibly different hub motion (the check has teeth)
    nom = simulate(base.with_model(modes=N), sig, 6.0, t_out=t_out, rtol=1e-8, atol=1e-10)
    assert np.max(np.abs(nom["theta"] - rig["theta"])) > 1e-5


# ----------------------------------------------------------------------------- prescribed hub

def _angle_signal(theta_T, T_f, t):
    th, thd, thdd, _ = cycloid(theta_T, T_f, t)
    return DriveSignal(t, np.c_[th, thd, thdd], names=("theta", "theta_dot", "theta_ddot"))


def test_prescribed_hub_follows_the_rigid_model_and_drives_the_arm_like_the_angle_drive():
    """Physical fact (§4 b): with coupling = false the hub obeys the RIGID model under the same torque
    (with T_des: θ = θ_des), and the arm rows are M_qq q̈ = b_q - M_qθ θ̈: the same arm motion as the
    angle drive with θ_des prescribed. Ignoring the arm's reaction on the hub gives a larger tip
    deflection than the coupled model (JSV 2001 paper, §10.1). em-cantilever arm, torque drive, 1 mode.
    Tolerances: 1e-6 rad (1 ms sampling of T_des: observed 1.6e-7) and 1e-5 of the tip amplitude
    (observed 1e-7; θ̇ is integrated in one model, interpolated from samples in the other)."""
    sc = torque_scene("em-cantilever", modes=1)
    T_f, t_end = T_F, 4.5
    t = np.linspace(0.0, t_end, int(round(t_end * 1000)) + 1)
    sig = designed_torque(sc, THETA_T, T_f)
    pres = simulate(sc.with_model(coupling=False), sig, t_end, t_out=t, rtol=1e-10, atol=1e-12)
    ang = simulate(sc.replace("drive.kind", "angle"), _angle_signal(THETA_T, T_f, t), t_end, t_out=t,
                   rtol=1e-10, atol=1e-12)
    coup = simulate(sc, sig, t_end, t_out=t, rtol=1e-10, atol=1e-12)
    assert pres.success and ang.success and coup.success
    np.testing.assert_allclose(pres["theta"], cycloid(THETA_T, T_f, t)[0], rtol=0, atol=1e-6)
    tip = np.max(np.abs(ang["tip_deflection"]))
    np.testing.assert_allclose(pres["tip_deflection"], ang["tip_deflection"], rtol=0, atol=1e-5 * tip)
    assert np.max(np.abs(pres["tip_deflection"])) > 1.01 * np.max(np.abs(coup["tip_deflection"]))
    assert np.max(np.abs(coup["theta"] - cycloid(THETA_T, T_f, t)[0])) > 1e-4   # coupled: the hub deviates


def test_angle_drive_torque_is_the_inverse_dynamics_of_the_coupled_model():
    """Physical fact: the angle drive's `torque` output is the hub torque needed to follow θ(t) with the
    flexible arm (§4 b). Fed back into the coupled torque-driven model it reproduces θ_des (to the 1 ms
    sampling of the torque: observed 2e-7 rad, allowed 2e-6) while the rigid T_des misses it by
    ~4e-4 rad; and the tip motion is the same (1e-4 of its amplitude; observed 6e-6)."""
    sc = torque_scene("em-cantilever", modes=1)
    t_end = 4.5
    t = np.linspace(0.0, t_end, int(round(t_end * 1000)) + 1)
    ang = simulate(sc.replace("drive.kind", "angle"), _angle_signal(THETA_T, T_F, t), t_end, t_out=t,
                   rtol=1e-10, atol=1e-12)
    fed = simulate(sc, DriveSignal(t, ang["torque"], names=("torque",)), t_end, t_out=t, rtol=1e-10, atol=1e-12)
    assert ang.success and fed.success
    th = cycloid(THETA_T, T_F, t)[0]
    np.testing.assert_allclose(fed["theta"], th, rtol=0, atol=2e-6)
    tip = np.max(np.abs(ang["tip_deflection"]))
    np.testing.assert_allclose(fed["tip_deflection"], ang["tip_deflection"], rtol=0, atol=1e-4 * tip)


# ----------------------------------------------------------------------------- 7. spin-up

def ten_metre_scene(shortening: str, N: int):
    """JSV ρ and EI on a 10 m arm (ω₁ = P₁²√β = 0.482 rad/s), clamped, η = 0, prescribed hub angle."""
    return scene_from_dict({"arm": {"length": 10.0, "rho": 4.015, "EI": 756.0}, "drive": {"kind": "angle"},
                            "model": {"modes": N, "shortening": shortening}})


def spin_up(Om: float, T_r: float, t_end: float, dt: float = 0.05) -> DriveSignal:
    """Hub rate rising smoothly (cycloidal acceleration) from 0 to Om over T_r, then constant."""
    t = np.arange(0.0, t_end + dt / 2, dt)
    tau, w = np.clip(t / T_r, 0, 1), 2 * math.pi
    thd = Om * (tau - np.sin(w * tau) / w)
    thdd = Om / T_r * (1 - np.cos(w * tau)) * (t <= T_r)
    th = np.where(t <= T_r, Om * T_r * (tau**2 / 2 + (np.cos(w * tau) - 1) / w**2), Om * T_r / 2 + Om * (t - T_r))
    return DriveSignal(t, np.c_[th, thd, thdd], names=("theta", "theta_dot", "theta_ddot"))


SPIN_T_R = 60.0


@pytest.mark.parametrize("N", [1, 3])
@pytest.mark.parametrize("shortening", ["quartic", "exact"])
def test_spin_up_above_first_frequency_stays_bounded_with_shortening(shortening, N):
    """Physical fact: centrifugal (geometric) stiffening keeps a spinning arm stable above its hub-locked
    frequency: Ω = 1.5 ω₁ gives ω² = ω₁²(1 + 0.193·2.25) > 0. The tip deflection stays small: below
    0.2 l during the 60 s ramp (the quasi-static bend from θ̈ is ~0.11 l) and below 0.05 l once the
    speed is constant (residual vibration only, ~1 cm observed)."""
    scene = ten_metre_scene(shortening, N)
    model = build_model(scene)
    w1 = model.modes.P[0] ** 2 * math.sqrt(scene.arm.EI / (scene.arm.rho * scene.arm.length**4))
    t_end = 150.0
    tr = simulate(model, spin_up(1.5 * w1, SPIN_T_R, t_end), t_end, t_out=np.linspace(0, t_end, 1501),
                  rtol=1e-9, atol=1e-11)
    assert tr.success, tr.message
    tip, l = np.abs(tr["tip_deflection"]), scene.arm.length
    assert tip.max() < 0.2 * l
    assert tip[tr.t > SPIN_T_R + 5].max() < 0.05 * l
    assert tip.max() > 1e-3 * l            # the ramp did bend the arm


@pytest.mark.parametrize("N", [1, pytest.param(3, marks=pytest.mark.slow)])
def test_spin_up_above_first_frequency_diverges_without_shortening(N):
    """Physical fact: the LIN arm (no shortening) only softens, ω² = ω₁² - Ω² (§4): above Ω = ω₁ it
    diverges. At Ω = 1.5 ω₁ the tip deflection exceeds the arm length (or the integrator gives up).
    With one mode the linear equation after the ramp is q̈ = (Ω² - ω₁²) q exactly, so the growth rate
    of the tip is √(Ω² - ω₁²) = 0.539 rad/s (checked to 1 % once the transient has died out)."""
    scene = ten_metre_scene("none", N)
    model = build_model(scene)
    w1 = model.modes.P[0] ** 2 * math.sqrt(scene.arm.EI / (scene.arm.rho * scene.arm.length**4))
    Om, t_end = 1.5 * w1, 80.0
    tr = simulate(model, spin_up(Om, SPIN_T_R, t_end), t_end, t_out=np.linspace(0, t_end, 801),
                  rtol=1e-9, atol=1e-11, stop_when_diverged=False)
    tip = np.abs(tr["tip_deflection"])
    assert (not tr.success) or tip.max() > scene.arm.length
    if N == 1:
        assert tr.success
        k1, k2 = np.searchsorted(tr.t, [SPIN_T_R + 10, t_end])
        rate = math.log(tip[k2] / tip[k1]) / (tr.t[k2] - tr.t[k1])
        assert rate == pytest.approx(math.sqrt(Om**2 - w1**2), rel=1e-2)
