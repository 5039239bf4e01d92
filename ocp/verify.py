"""Verification of any drive signal on any scene, and the manoeuvre metrics of spec §10.3.

This module knows nothing of how a signal was designed (rigid inverse dynamics, shaping, optimisation): it takes
a scene, a sampled ``DriveSignal``, the slew time ``T`` [s] and the target angle ``theta_T`` [rad], simulates over
[0, 2T] (or ``t_end``) and measures the result. The residual window is [T, 2T]; its frequencies are
``ocp.spectra``'s; the checks over a band of parameters are ``ocp.bands``'.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import numpy as np

from model import motor
from model.errors import InputError, SimulationFailed
from model.scene import MAX_MODES, Scene
from model.simulate import DriveSignal, Trajectory, simulate
from ocp.spectra import NEGLIGIBLE, dominant_frequency, zero_crossing_frequency


@dataclass(frozen=True)
class ResidualMetrics:
    """Manoeuvre metrics of spec §10.3 (SI units; None where a signal is absent or has no residual).

    residual_amplitude [m]: (max - min)/2 of tip_deflection over [T, 2T]; residual_frequency_hz: FFT peak of it;
    residual_frequency_zc_hz: zero-crossing estimate; peak_tip_deflection [m]: max |tip_deflection| on [0, T];
    angle_error_T, final_angle_error [rad]: theta - theta_T at T and at 2T (the window end);
    current_residual_frequency_hz: FFT peak of the armature current over [T, 2T] (trend removed);
    theta_rest [rad]: the rest angle the hub will reach (spec §9 property 2), evaluated at the window end,
    and theta_rest_spread [rad]: its max - min over [T, 2T] (0 for an exact integration); hub_swing [rad]: max - min of
    theta over the window, theta_mean [rad]: its mean there (the hub's residual motion, used by the verdict).
    """

    residual_amplitude: float
    residual_frequency_hz: float | None
    residual_frequency_zc_hz: float | None
    peak_tip_deflection: float
    angle_error_T: float
    final_angle_error: float
    current_residual_frequency_hz: float | None
    theta_rest: float | None
    theta_rest_spread: float | None
    hub_swing: float
    theta_mean: float

    def to_dict(self) -> dict:
        return asdict(self)


def rest_angle(traj: Trajectory, scene: Scene) -> np.ndarray | None:
    """theta_rest(t) = theta + (H + k_t L_a i / R_a) / (B + k_t k_e / R_a) [rad] (spec §9 property 2), shape (n,).

    Valid where the drive is zero (after the slew): the angle at which the hub comes to rest. For a torque drive
    the motor terms vanish (theta + H/B); None when B = 0 there (the hub never stops), or for an angle drive.
    H is the trajectory's ``angular_momentum`` output [kg m^2/s], i its ``current`` [A].
    """
    m, kind = scene.motor, scene.drive.kind
    H = traj["angular_momentum"]
    if kind == "voltage":
        L_a = m.L_a if scene.model.inductance else 0.0
        return motor.rest_angle(traj["theta"], H, m.B, traj["current"], m.R_a, L_a, m.torque_constant,
                                m.emf_constant)
    if kind == "torque" and m.B > 0:
        return motor.rest_angle(traj["theta"], H, m.B)
    return None


def residual_metrics(traj: Trajectory, T: float, theta_T: float, scene: Scene | None = None,
                     t_end: float | None = None) -> ResidualMetrics:
    """Metrics of a trajectory for a slew of ``theta_T`` [rad] in ``T`` [s]; residual window [T, t_end]
    (default 2T, clipped to the trajectory). ``scene`` (optional) enables theta_rest. Raises SimulationFailed
    when the trajectory stops before T (a failed or a stopped-when-invalid run has no residual window)."""
    t = traj.t
    if t[-1] < T * (1 - 1e-9):
        raise SimulationFailed(f"the simulation stopped at t = {t[-1]:.4g} s, before the slew time T = {T:g} s: "
                               f"{traj.message}")
    t_end = min(2.0 * T if t_end is None else t_end, float(t[-1]))
    tol = 1e-9 * T
    slew, window = t <= T + tol, (t >= T - tol) & (t <= t_end + tol)
    tw = t[window]
    names = traj.state_names + traj.output_names
    tip = traj["tip_deflection"] if "tip_deflection" in names else np.zeros_like(t)
    theta = traj["theta"]   # a state, or the input of an angle drive
    tip_scale = float(np.max(np.abs(tip)))
    current_f = None
    if "current" in names and np.all(np.isfinite(traj["current"])):
        current = traj["current"]
        current_f = dominant_frequency(tw, current[window], scale=float(np.max(np.abs(current))))
    rest = rest_angle(traj, scene) if scene is not None else None
    return ResidualMetrics(
        residual_amplitude=float(np.ptp(tip[window]) / 2.0),
        residual_frequency_hz=dominant_frequency(tw, tip[window], scale=tip_scale) if tip_scale > 0 else None,
        residual_frequency_zc_hz=(zero_crossing_frequency(tw, tip[window])
                                  if np.ptp(tip[window]) > NEGLIGIBLE * tip_scale else None),
        peak_tip_deflection=float(np.max(np.abs(tip[slew]))),
        angle_error_T=float(np.interp(T, t, theta) - theta_T),
        final_angle_error=float(np.interp(t_end, t, theta) - theta_T),
        current_residual_frequency_hz=current_f,
        theta_rest=None if rest is None else float(np.interp(t_end, t, rest)),
        theta_rest_spread=None if rest is None else float(np.ptp(rest[window])),
        hub_swing=float(np.ptp(theta[window])),
        theta_mean=float(np.mean(theta[window])),
    )


LIMIT_RTOL = 1e-3
"""The one tolerance of every limit verdict: a re-simulated peak may exceed its limit by 0.1 % (the collocation
bounds the current only at its points, and a design exactly at a limit on the rigid model reads slightly more on
the flexible one); a drive rated vmax/imax has far more margin than that."""
ANGLE_RTOL = 1e-4
"""Relative angle tolerance of the verdict (of |theta_T|): 50x the transcription's own rest-angle error (1.8e-6
relative, em-Ke0.2) and the 1 ms sampling's quadrature error of the input (1.4e-7), far below what an encoder
resolves, so only a real miss fails (a wrong sign, a slew cut short by a limit, a drifting hub). The integrator's
own bound, 10 (rtol |theta_T| + atol), is the floor when it is larger."""


def angle_tolerance(theta_T: float, rtol: float, atol: float) -> float:
    """The verdict's angle tolerance [rad] for a slew of theta_T [rad] simulated at rtol, atol (see ANGLE_RTOL)."""
    return max(ANGLE_RTOL * abs(theta_T), 10.0 * (rtol * abs(theta_T) + atol))


def exceeds(value: float | None, limit: float | None) -> bool:
    """Whether a re-simulated peak ``value`` breaks its ``limit`` by more than LIMIT_RTOL (the one test of every
    limit verdict; False without a limit or a value)."""
    return limit is not None and value is not None and not value <= limit * (1 + LIMIT_RTOL)


@dataclass(frozen=True)
class LimitVerdict:
    """The drive limits of a verified design, judged on the re-simulated signals over the whole run.

    peak_input: max |V| [V] (voltage drive) or |torque| [N m] (torque drive); peak_current [A] (None without a
    motor circuit); vmax bounds the input (V, or N m for a torque drive), imax the current [A] (None: no limit);
    tolerance: LIMIT_RTOL; violations: one phrase per broken limit, e.g. "10.4 A > imax 10 A".
    """

    within_limits: bool
    peak_input: float | None
    peak_current: float | None
    vmax: float | None
    imax: float | None
    tolerance: float
    violations: tuple[str, ...]

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Verdict:
    """Whether a verified design did what its request said (every part computed here, for every design).

    angle_tolerance [rad] (``angle_tolerance``); angle_error_T [rad]: theta(T) - theta_T, which must lie within the
    tolerance plus the hub's own residual swing over the residual window (hub_swing [rad], max - min: the ringing
    moves the hub too, and the residual amplitude judges that); rest_angle_error [rad]: where the hub comes to rest minus theta_T
    (spec §9 property 2), within the tolerance; for a torque drive without friction the mean angle over the window,
    within the tolerance plus half the swing, and the drift H(T) T / J over one slew time within the tolerance; limits: the LimitVerdict;
    simulated: the integration reached the end inside its model's validity; solver_status: the optimiser's
    status (None for a design without one), accepted only as "Solve_Succeeded". ``ok`` and ``failures`` (one
    phrase each) sum it up.
    """

    ok: bool
    failures: tuple[str, ...]
    angle_tolerance: float
    angle_error_T: float
    hub_swing: float
    rest_angle_error: float | None
    limits: LimitVerdict
    simulated: bool
    solver_status: str | None

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def reason(self) -> str:
        """The failures in one line ("" when ok)."""
        return "; ".join(self.failures)


@dataclass(frozen=True, eq=False)
class Verification:
    """A drive signal checked on a scene: the trajectory and its metrics.

    peak_voltage [V], peak_current [A], peak_torque [N m]: max |.| over the run (the input's samples included,
    so a jump's left limit counts); None where the model has no such signal.
    """

    scene: Scene
    T: float
    theta_T: float
    metrics: ResidualMetrics
    peak_voltage: float | None
    peak_current: float | None
    peak_torque: float | None
    trajectory: Trajectory

    @property
    def success(self) -> bool:
        return self.trajectory.success

    def limit_verdict(self, vmax: float | None, imax: float | None) -> LimitVerdict:
        """The limits on the re-simulated signals: |input| <= vmax (V, or N m for a torque drive) and
        |i| <= imax [A], each within LIMIT_RTOL. An imax on a drive without a motor circuit is an InputError."""
        torque = self.scene.drive.kind == "torque"
        if imax is not None and self.scene.drive.kind != "voltage":
            raise InputError(f"imax = {imax!r}: has no meaning for a {self.scene.drive.kind} drive (no motor circuit)")
        peak = self.peak_torque if torque else self.peak_voltage
        unit, violations = ("N m" if torque else "V"), []
        for name, value, limit, u in (("vmax", peak, vmax, unit), ("imax", self.peak_current, imax, "A")):
            if exceeds(value, limit):
                violations.append(f"{value:.4g} {u} > {name} {limit:g} {u}")
        return LimitVerdict(not violations, peak, self.peak_current, vmax, imax, LIMIT_RTOL, tuple(violations))

    def verdict(self, vmax: float | None = None, imax: float | None = None,
                solver_status: str | None = None) -> Verdict:
        """The verdict of this verification against its request (see Verdict), with the drive limits vmax, imax."""
        traj, m, T, th = self.trajectory, self.metrics, self.T, self.theta_T
        tol = angle_tolerance(th, traj.stats.get("rtol", 1e-8), traj.stats.get("atol", 1e-10))
        swing = m.hub_swing
        failures = []
        if not traj.success:
            failures.append(f"the simulation failed: {traj.message}")
        elif not traj.valid:
            failures.append(f"outside its model's validity: {traj.validity.message}")
        if not abs(m.angle_error_T) <= tol + swing:
            failures.append(f"angle at T misses theta_T by {m.angle_error_T:.3g} rad (tolerance {tol:.2g} rad "
                            f"+ the hub's residual swing {swing:.2g} rad)")
        rest, rest_tol = m.theta_rest, tol
        if rest is None and self.scene.drive.kind == "torque":      # no friction: the hub swings about its mean
            rest, rest_tol = m.theta_mean, tol + swing / 2
            H_T = float(traj["angular_momentum"][np.searchsorted(traj.t, T * (1 - 1e-9))])
            drift = H_T * T / self.scene.inertia_total
            if not abs(drift) <= tol:
                failures.append(f"the hub drifts {drift:.3g} rad per slew time after T (tolerance {tol:.2g} rad)")
        rest_error = None if rest is None else rest - th
        if rest_error is not None and not abs(rest_error) <= rest_tol:
            failures.append(f"the hub comes to rest {rest_error:.3g} rad from theta_T (tolerance {rest_tol:.2g} rad)")
        limits = self.limit_verdict(vmax, imax)
        failures += [f"breaks a limit: {v}" for v in limits.violations]
        if solver_status is not None and solver_status != "Solve_Succeeded":
            failures.append(f"the solver did not converge (status {solver_status})")
        return Verdict(not failures, tuple(failures), tol, m.angle_error_T, swing, rest_error, limits,
                       traj.success and traj.valid, solver_status)

    def to_dict(self) -> dict:
        """Scalars (for summary.json)."""
        return {"scene": self.scene.name, "level": self.scene.model.level, "success": self.success,
                "message": self.trajectory.message, "T": self.T, "theta_T": self.theta_T,
                "peak_voltage": self.peak_voltage, "peak_current": self.peak_current,
                "peak_torque": self.peak_torque, **self.metrics.to_dict()}


def _peak(traj: Trajectory, signal: DriveSignal, name: str, t_end: float) -> float | None:
    values = []
    if name in traj.state_names + traj.output_names + traj.input_names:
        values.append(np.abs(traj[name]))
    if name in signal.names:
        values.append(np.abs(signal.values[signal.t <= t_end, signal.names.index(name)]))
    values = [v[np.isfinite(v)] for v in values]
    return float(max(np.max(v) for v in values)) if values and any(v.size for v in values) else None


def verify(scene: Scene, signal: DriveSignal, T: float, theta_T: float, t_end: float | None = None,
           **simulate_options) -> Verification:
    """Simulate ``signal`` on ``scene`` over [0, t_end] (default 2T) [s] and measure it against a slew of
    ``theta_T`` [rad] in ``T`` [s]. ``simulate_options`` go to ``model.simulate.simulate`` (rtol, atol, ...;
    ``compiled`` defaults to "auto": a large right-hand side, such as the high-fidelity scene's, is compiled)."""
    t_end = 2.0 * T if t_end is None else t_end
    traj = simulate(scene, signal, t_end, **{"compiled": "auto", **simulate_options})
    return measured(scene, signal, traj, T, theta_T, t_end)


def measured(scene: Scene, signal: DriveSignal, traj: Trajectory, T: float, theta_T: float,
             t_end: float) -> Verification:
    """The Verification of a simulation ``traj`` of ``signal`` on ``scene`` over [0, t_end] [s] already run (a
    study runs its own, batched): residual metrics against a slew of theta_T [rad] in T [s], the drive's peaks."""
    return Verification(scene, T, theta_T, residual_metrics(traj, T, theta_T, scene, t_end),
                        _peak(traj, signal, "voltage", t_end), _peak(traj, signal, "current", t_end),
                        _peak(traj, signal, "torque", t_end), traj)


def high_fidelity(scene: Scene, extra_modes: int = 3) -> Scene:
    """The higher-fidelity check scene: ``extra_modes`` more assumed modes (at most 8) and exact shortening
    (a rigid scene is returned unchanged)."""
    if scene.model.rigid:
        return scene
    return dataclasses.replace(scene.with_model(modes=min(scene.model.modes + extra_modes, MAX_MODES),
                                                shortening="exact", linearized=False),
                               name=f"{scene.name}-hifi")


def collocation_mismatch(scene: Scene, signal: DriveSignal, t_knots: np.ndarray, x_knots: np.ndarray,
                         rtol: float = 1e-10, atol: float = 1e-12) -> dict:
    """Collocation-vs-simulation gap: simulate ``signal`` on ``scene`` (the model the NLP was built on; compiled as
    ``simulate``'s "auto" says) and compare with the transcription's states ``x_knots`` (shape (K+1, nx)) at the
    knot times ``t_knots`` [s].

    Returns {"max_abs": {state: max |x_sim - x_col|}, "max_relative": max over states of that difference over
    the state's peak |x_col|, "final": {state: x_sim(T) - x_col(T)}}.
    """
    traj = simulate(scene, signal, float(t_knots[-1]), t_out=np.asarray(t_knots, float), rtol=rtol, atol=atol,
                    compiled="auto")
    diff = traj.x - x_knots
    peak = np.maximum(np.max(np.abs(x_knots), axis=0), 1e-300)
    names = traj.state_names
    return {"max_abs": {n: float(np.max(np.abs(diff[:, i]))) for i, n in enumerate(names)},
            "max_relative": float(np.max(np.max(np.abs(diff), axis=0) / peak)),
            "final": {n: float(diff[-1, i]) for i, n in enumerate(names)}}
