"""What a slew's NLP is built from: the scene it is optimised on (the electrical choice), the robust samples of a
band, and the rigid cycloidal reference that gives the NLP its scales and first guess (``ocp.transcription``)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from model.analysis import drive_modes, residual_gramian
from model.dynamics import Model, build_model
from model.errors import FlexarmError, InputError, SceneError
from model.scene import Scene
from ocp.bands import simulate_group
from ocp.collocation import CollocationSolution
from ocp.inverse import rigid_design
from ocp.profiles import make_profile
from ocp.robust import relative_band
from ocp.transcription import Scaling, SlewRequest

ELECTRICAL = ("auto", "keep", "eliminate")
ROBUST_POINTS = 9
"""Fewest robust samples along each field of the band, evenly spaced from its lo to its hi (``sample_scenes``)."""
ROBUST_FREQUENCY_STEP = 0.0125
"""Largest relative step of the first drive-connected frequency between neighbouring robust samples of a field:
more samples for a field whose band moves the mode more (em-Ke0.2, EI +-10 %: steps of 2.5 % of EI, 1.25 % of
the frequency, kept the band below ZVD between the samples; 5 % steps left 1.8 x ZVD there)."""
MAX_ROBUST_POINTS = 33
"""Most robust samples a field (EI x 0.64..1.44, the first frequency +-20 %, takes 33)."""

def optimisation_scene(scene: Scene, T: float, K: int, electrical: str = "auto") -> tuple[Scene, str]:
    """The scene the NLP is built on and the electrical choice made ("kept" or "eliminated")."""
    if electrical not in ELECTRICAL:
        raise InputError(f"electrical = {electrical!r}: must be one of {ELECTRICAL}")
    if scene.drive.kind != "voltage" or not scene.model.inductance:
        return scene, "none"
    tau_e = scene.motor.L_a / scene.motor.R_a
    eliminate = electrical == "eliminate" or (electrical == "auto" and tau_e < 0.02 * T / K)
    return (scene.with_model(inductance=False), "eliminated") if eliminate else (scene, "kept")


@dataclass(frozen=True, eq=False)
class RigidReference:
    """The rigid cycloidal design simulated on every sample: the NLP's ``scaling``, the scaled first guess
    ``xk`` (S, K+1, nx), ``xc`` (S, K, d, nx), ``u`` (K+1,) linear or (K,) zoh, and each sample's vibration
    energy at T ``E_rigid_T`` (S,) [J]."""

    scaling: Scaling
    xk: np.ndarray
    xc: np.ndarray
    u: np.ndarray
    E_rigid_T: list


def rigid_reference(models, request: SlewRequest, mesh) -> RigidReference:
    """Simulate the rigid cycloidal design of ``request`` (on the first sample's scene) on every sample model at
    the knot and collocation times of ``mesh`` (K, d, tau, opts.hold: a Transcription); derive the scales (module
    docstring of ``ocp.transcription``) and the scaled initial guess."""
    theta_T, T, imax = request.theta_T, request.T, request.imax
    scene = models[0].scene
    design = rigid_design(scene, make_profile("cycloidal", theta_T, T))
    K, d = mesh.K, mesh.d
    t_k = np.linspace(0.0, T, K + 1)
    t_c = ((np.arange(K)[:, None] + mesh.tau[None, :]) * (T / K)).ravel()
    t_out = np.unique(np.r_[np.linspace(0, T, 2001), t_k, t_c])
    trajs = simulate_group(list(models), design.signal, T, t_out)   # a robust slew's samples, batched
    names = models[0].state_names
    xscale = np.ones(len(names))
    X = np.vstack([tr_.x for tr_ in trajs])
    for i, n in enumerate(names):
        peak = float(np.max(np.abs(X[:, i])))
        if n == "theta":
            xscale[i] = abs(theta_T)
        elif n == "theta_dot":
            xscale[i] = abs(theta_T) / T
        elif n == "current":
            xscale[i] = imax if imax is not None else max(peak, 1e-9)
        else:
            xscale[i] = max(peak, 1e-9)
    # every modal scale at least 1e-3 of the largest one of its kind (a mode the design barely excites)
    for kind in ("q", "q_dot"):
        idx = [i for i, n in enumerate(names) if n.startswith("q") and n.endswith("_dot") == (kind == "q_dot")]
        if idx:
            top = max(xscale[idx])
            xscale[idx] = np.maximum(xscale[idx], 1e-3 * top)
    u_peak = float(np.max(np.abs(design.signal.values)))
    u_scale = request.umax if request.umax is not None else u_peak
    i_scale = xscale[names.index("current")] if "current" in names else (
        imax if imax is not None else (design.peak_current or 1.0))
    E = [tr_["vibration_energy"] for tr_ in trajs]
    E_ref = max(float(np.max(e)) for e in E)
    if not E_ref > 0:
        E_ref = 0.5 * scene.inertia_total * (theta_T / T) ** 2 * 1e-3
    xk = np.stack([np.array([np.interp(t_k, tr_.t, tr_.x[:, i]) for i in range(len(names))]).T / xscale
                   for tr_ in trajs])
    xc = np.stack([np.array([np.interp(t_c, tr_.t, tr_.x[:, i]) for i in range(len(names))]).T.reshape(K, d, -1)
                   / xscale for tr_ in trajs])
    if mesh.opts.hold == "linear":
        u = design.signal(t_k)[:, 0] / u_scale
        u[-1] = 0.0
    else:
        u = design.signal((t_k[:-1] + t_k[1:]) / 2)[:, 0] / u_scale
    return RigidReference(Scaling(xscale, u_scale, i_scale, E_ref, residual_forms(models, trajs[0], T)), xk, xc, u,
                          [float(np.interp(T, tr_.t, e)) for tr_, e in zip(trajs, E)])


def residual_forms(models, rigid, T: float) -> np.ndarray | None:
    """F_s / R_ref (S, nx, nx) of a robust slew's samples (``ocp.transcription``'s module docstring): each sample's
    ``residual_gramian`` over the horizon T, over R_ref = 1/2 y_peak^2 T, y_peak [m] the peak tip deflection of
    ``rigid`` (the rigid design's Trajectory on the nominal). None for one sample or a rigid arm."""
    if len(models) == 1 or models[0].n_modes == 0:
        return None
    y_peak = float(np.max(np.abs(rigid["tip_deflection"])))
    R_ref = 0.5 * max(y_peak, 1e-12) ** 2 * T
    return np.stack([residual_gramian(m, T) for m in models]) / R_ref


def guess_from_solution(tr, prev: CollocationSolution, scaling: Scaling, T: float) -> np.ndarray:
    """Scaled guess on tr's mesh (a Transcription) of a slew of T [s] by interpolating a previous solution (states,
    input)."""
    xscale, u_scale = scaling.xscale, scaling.u_scale
    K, d = tr.K, tr.d
    t_k = np.linspace(0.0, T, K + 1)
    t_c = ((np.arange(K)[:, None] + tr.tau[None, :]) * (T / K)).ravel()
    S = prev.x.shape[0]
    ts = np.r_[prev.t, prev.t_colloc.ravel()]
    order = np.argsort(ts)
    xk, xc = [], []
    for s in range(S):
        allx = np.vstack([prev.x[s], prev.x_colloc[s].reshape(-1, prev.x.shape[2])])[order]
        tt = ts[order]
        xk.append(np.array([np.interp(t_k, tt, allx[:, i]) for i in range(allx.shape[1])]).T / xscale)
        xc.append(np.array([np.interp(t_c, tt, allx[:, i]) for i in range(allx.shape[1])]).T.reshape(K, d, -1)
                  / xscale)
    if tr.opts.hold == "linear":
        u = prev.signal(t_k)[:, 0] / u_scale
    else:
        u = prev.signal((t_k[:-1] + t_k[1:]) / 2)[:, 0] / u_scale
    return tr.pack_guess(np.stack(xk), np.stack(xc), u)


def robust_band(scene: Scene, robust: dict | None) -> dict[str, tuple[float, float]]:
    """The band of a robust slew as {dotted scene field: (lo, hi)} absolute values (SI units), lo < hi.

    ``robust`` maps fields to (lo, hi) absolute values, or to a fraction f: nominal x (1 -+ f), or 0..f where the
    nominal is 0 (e.g. payload.mass on a scene without payload). A field that is infinite at nominal (a clamped
    root's K_e) or a value the scene rejects is an InputError naming the field."""
    band = {}
    for name, spec in (robust or {}).items():
        try:
            nominal = scene.value(name)
        except SceneError:
            raise InputError(f"robust {name} = {spec!r}: unknown scene field") from None
        if isinstance(nominal, bool) or not isinstance(nominal, (int, float)):
            raise InputError(f"robust {name} = {spec!r}: not a numeric physics field")
        if not math.isfinite(nominal):
            raise InputError(f"robust {name} = {spec!r}: the nominal value is {nominal}: nothing to vary")
        if isinstance(spec, (tuple, list)) and len(spec) == 2:
            lo, hi = float(spec[0]), float(spec[1])
        elif isinstance(spec, (int, float)) and not isinstance(spec, bool) and 0 < spec:
            lo, hi = relative_band(nominal, spec)
        else:
            raise InputError(f"robust {name} = {spec!r}: must be a fraction > 0 or a range (lo, hi)")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InputError(f"robust {name} = {spec!r}: the band needs finite lo < hi")
        for value in (lo, hi):
            try:
                scene.replace(name, value)
            except FlexarmError as exc:
                raise InputError(f"robust {name} = {spec!r}: {exc}") from None
        band[name] = (lo, hi)
    return band


def sample_scenes(scene: Scene, band: dict[str, tuple[float, float]]) -> list[Scene]:
    """The nominal scene first; then, along each field of the ``band`` ({field: (lo, hi)}, see ``robust_band``),
    ``robust_points`` evenly spaced values from lo to hi (the other fields nominal; a value equal to the nominal
    is skipped); then, for two or more fields, the corners of the band and the points of ``frequency_fill``. The
    samples thus grow with the number of fields, not as a grid.

    Sparser samples left the band between them unprotected (em-Ke0.2, EI +-10 %, worst residual against ZVD's
    at the same EI): {0.9, 1, 1.1} left 0.80 mm at EI x 0.95 (15 x ZVD); steps of 5 % left 40 um at x 0.925
    (1.8 x ZVD); steps of 2.5 % stay below ZVD everywhere (tests/test_slew.py checks 41 points of the band)."""
    out = [scene]
    for name, (lo, hi) in band.items():
        nominal = scene.value(name)
        out += [scene.replace(name, float(v)) for v in np.linspace(lo, hi, robust_points(scene, name, lo, hi))
                if not math.isclose(v, nominal, rel_tol=1e-12, abs_tol=0.0)]
    if len(band) > 1:
        out += [_at(scene, dict(corner)) for corner in itertools.product(*[[(n, lo), (n, hi)]
                                                                          for n, (lo, hi) in band.items()])]
        out += frequency_fill(scene, band, out)
    return out


SHAPE_FIELDS = ("payload.mass", "payload.inertia", "root.K_e")
"""Scene fields that change the arm's hub-locked mode shapes, so that each value is a model structure of its own."""


def sample_models(samples: list[Scene], band: dict) -> tuple[Model, ...]:
    """The models of a robust slew's samples (the nominal first). Over a band of a SHAPE_FIELDS field every sample
    takes the nominal's modes as its Ritz basis (``build_model(..., basis=)``): one structure, so the NLP
    evaluates one Function (compiled, by its many instances) for all of them, where exact modes made each sample a
    structure of its own in the virtual machine (em-Ke0.2, EI +-20 %, payload 0..0.1 kg, K_e +-30 %: 50 of 74,
    ~6.5 s an Ipopt iteration). The basis costs the samples <= 1e-3 of their first frequency at 3 modes
    (tests/test_modal_form.py), against the ROBUST_FREQUENCY_STEP between them; the nominal is exact, and the
    verification and the band checks simulate every scene on its own modes."""
    if not on_nominal_modes(band):
        return tuple(build_model(s) for s in samples)
    return tuple(build_model(s, basis=samples[0]) for s in samples)


def on_nominal_modes(band: dict) -> bool:
    """Whether ``sample_models`` builds the samples of ``band`` on the nominal's modes (a SHAPE_FIELDS field)."""
    return any(name in SHAPE_FIELDS for name in band)


def sample_values(samples: list[Scene], band: dict) -> tuple[dict[str, float], ...]:
    """Each sample's values of the band's fields ({dotted field: value}, SI units), in the samples' order."""
    return tuple({name: float(s.value(name)) for name in band} for s in samples)


def _at(scene: Scene, values: dict[str, float]) -> Scene:
    for name, value in values.items():
        scene = scene.replace(name, float(value))
    return scene


def _first_frequency(scene: Scene) -> float:
    return float(drive_modes(build_model(scene)).natural_frequency_hz[0]) if not scene.model.rigid else 0.0


def frequency_fill(scene: Scene, band: dict[str, tuple[float, float]], samples: list[Scene]) -> list[Scene]:
    """Interior samples of a band of several fields where the others leave the first drive-connected frequency
    uncovered: the axes and corners reach f1 values the band spans only at its corners (em-Ke0.2, EI +-20 %,
    payload.mass 0..0.1 kg, root.K_e +-30 %: f1 x 0.75..1.22, with no sample between x 0.77 and x 0.86, where the
    worst of 200 random points was). Wherever two samples' f1 differ by more than ROBUST_FREQUENCY_STEP
    (relative), points are added on the diagonal from the band's lowest-f1 corner to its highest (through the
    interior) at evenly spaced log f1 in the gap. [] for a rigid model (f1 undefined) or a band without gaps."""
    if scene.model.rigid:
        return []
    corners = [dict(c) for c in itertools.product(*[[(n, lo), (n, hi)] for n, (lo, hi) in band.items()])]
    f_corner = [_first_frequency(_at(scene, c)) for c in corners]
    lo, hi = corners[int(np.argmin(f_corner))], corners[int(np.argmax(f_corner))]
    s = np.linspace(0.0, 1.0, ROBUST_POINTS)     # f1 is smooth along it: 9 points place the fill to ~0.1 % of f1
    diagonal = [{n: lo[n] + x * (hi[n] - lo[n]) for n in band} for x in s]
    log_f = np.log([_first_frequency(_at(scene, d)) for d in diagonal])
    if np.any(np.diff(log_f) <= 0):          # not monotone along the diagonal: no interpolation to trust
        return []
    covered = np.sort(np.log([_first_frequency(x) for x in samples]))
    out = []
    for a, b in zip(covered[:-1], covered[1:]):
        n = math.ceil((b - a) / ROBUST_FREQUENCY_STEP - 1e-9) - 1
        for target in a + (b - a) * np.arange(1, n + 1) / (n + 1) if n > 0 else ():
            x = float(np.interp(target, log_f, s))
            out.append(_at(scene, {k: lo[k] + x * (hi[k] - lo[k]) for k in band}))
    return out


def robust_points(scene: Scene, name: str, lo: float, hi: float) -> int:
    """Samples along one field of a band: enough that the first drive-connected frequency moves by at most
    ROBUST_FREQUENCY_STEP between neighbours (ROBUST_POINTS..MAX_ROBUST_POINTS; ROBUST_POINTS for a rigid arm)."""
    if scene.model.rigid:
        return ROBUST_POINTS
    f_lo, f_hi = (_first_frequency(scene.replace(name, v)) for v in (lo, hi))
    steps = math.ceil(abs(math.log(f_hi / f_lo)) / ROBUST_FREQUENCY_STEP - 1e-9)
    return int(min(max(steps + 1, ROBUST_POINTS), MAX_ROBUST_POINTS))
