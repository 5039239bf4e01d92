"""Direct collocation of the scene's own dynamics Function ``model.ode`` for rest-to-rest slews.

The transcription (``transcribe``) is built ONCE per model structure, K, degree, scheme and hold, and cached;
every physical number (slew time T [s], angle theta_T [rad], the parameter vector ``p`` of each sample, the
variable scales, weights) is an NLP parameter or a bound, so a new slew re-solves the same NLP.

Scaled variables (tilde): tau = t/T in [0, 1] on K equal intervals of length h = 1/K;
x = S x~ with S = diag(scales): theta by theta_T, q_i by the rigid design's peak |q_i|, theta_dot by
theta_T/T, q_i_dot by that peak times 2 pi f_i (or /T), current by i_scale; the input by u_scale, so
dx~/dtau = T S^-1 ode(S x~, u_scale u~, p).

Input parameterisation, exactly what the exported ``DriveSignal`` holds:

* ``hold="linear"``: one value per interval boundary, linear in between. The knot value v~_k is a STATE of
  stage k and the increment s~_k = v~_{k+1} - v~_k a control, so the input at collocation point tau_j of
  interval k is v~_k + tau_j s~_k (exact linear interpolation) and the stage structure stays intact.
* ``hold="zoh"``: one value u~_k per interval (a control); the previous value is carried as a state so that
  the jump penalty stays stage-wise.

Layout (fatrop's stage structure): variables ``[z_0, w_0, z_1, w_1, ..., z_K]`` with the stage state
z_k = [x~ of every sample, v~_k (linear) or u~_{k-1} (zoh), the previous increment s~_{k-1} (linear) or jump
u~_{k-1} - u~_{k-2} (zoh) for the kink penalty, (T~ for free time), (eta, the epigraph variable of a worst-case
objective)] and the stage control w_k = [s~_k or u~_k, collocation states of every sample];
constraints per stage in order: the gap z_{k+1} - F(z_k, w_k) = 0 (x_{k+1} enters with coefficient +1),
then the collocation equations and the path rows of stage k; last, the terminal rows of stage K.
Rest at theta = 0 at t = 0 (input starting from 0 with a zero previous increment: a voltage jump at 0 would
excite the electrical pole the mesh does not resolve) and the hub at rest at theta_T at T (theta_dot = 0,
current 0, input 0 for the linear hold) are bounds on z_0 and z_K; where the hub comes to rest is also a
terminal equality on the input's exact integral (``Transcription._rest_row``, carried as a stage state), so the
re-simulated hub rests at theta_T whatever the transcription's error.

Robust samples share the input. Only the nominal sample (the first) is bound to rest at theta_T; every other
sample counts its whole mechanical energy at T (the hub's motion included) in place of the vibration energy.
Rest bounds on every sample would be near-duplicate rows (the samples' hub angles answer the input almost
identically), and that degenerate NLP failed (em-Ke0.2, EI +-10 %, K = 60: fatrop failed, Ipopt
Error_In_Step_Computation after 336 iterations).

Path rows (each a scaled value whose bounds are set at solve time, +-inf when no limit): the input and the
current at every collocation point and at every knot, optionally theta_dot and tip deflection there.

Objective (dimensionless, documented weights)::

    w_vib * E(T) / E_ref          vibration_energy output at T (U + 1/2 q_dot' M_qq q_dot) [J] over E_ref [J],
                                   mean over samples, or the worst one via an epigraph variable
  + w_smooth * int_0^1 (du~/dtau)^2 dtau     (linear hold: sum s~_k^2 / h; zoh: sum of squared jumps / h)
  + w_kink * int_0^1 (d^2u~/dtau^2)^2 dtau  (sum over the knots of (s~_k - s~_{k-1})^2 / h^3, the kinks from
                                              rest at 0 and to the zero input after T included; zoh: of the
                                              jumps' differences)
  + w_copper * int_0^1 (i / i_scale)^2 dtau  (Gauss weights of the collocation points; R_a i^2 in units of
                                              R_a i_scale^2)
  + w_time * T / T_ref                        (free time only)

Solvers: Ipopt (MUMPS) and fatrop (structure detection ``auto`` with the ``equality`` flags, stage layout as
above), both given the NLP's derivatives built stage by stage (``ocp.stagewise``; optionally compiled). ``Transcription.solve`` raises ``model.errors.SolverFailed`` on any unsuccessful return.
"""

from __future__ import annotations

import functools
import os
import pickle
import select
import signal
import sys
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from model.dynamics import PARAM_NAMES, Model, structure_key
from model.errors import InputError, SolverFailed
from model.simulate import DriveSignal

from .stagewise import stagewise_nlp

SCHEMES = ("radau", "legendre")
FIXED_TIME_OBJECTIVE_SCALE = 1e3
"""Factor on a fixed-time objective handed to the solver: a good slew leaves 1e-6..1e-5 of E_ref, and with an
objective that small Ipopt's stopping test (scaled dual infeasibility) stalls at "acceptable" after hundreds of
iterations (em-Ke0.2, K = 100: 270 iterations unscaled, 12 with the factor, same optimum). Reported objectives
are unscaled."""
HOLDS = ("linear", "zoh")


def collocation_tables(degree: int, scheme: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Roots tau (d,), derivative matrix C (d+1, d), end weights D (d+1,) of the Lagrange
    basis on [0, tau_1..tau_d] (tau_0 = 0), and the quadrature weights B (d,) of the collocation points."""
    if scheme not in SCHEMES:
        raise InputError(f"scheme = {scheme!r}: must be one of {SCHEMES}")
    if not (isinstance(degree, int) and 1 <= degree <= 5):
        raise InputError(f"degree = {degree!r}: must be an integer in 1..5")
    tau = np.array(ca.collocation_points(degree, scheme))
    nodes = np.r_[0.0, tau]
    C = np.zeros((degree + 1, degree))
    D = np.zeros(degree + 1)
    B = np.zeros(degree)
    for j in range(degree + 1):
        others = np.delete(nodes, j)
        basis = np.poly1d([1.0])
        for r in others:
            basis *= np.poly1d([1.0, -r]) / (nodes[j] - r)
        D[j] = basis(1.0)
        deriv = basis.deriv()
        C[j] = deriv(tau)
    for j in range(degree):     # Gauss-Legendre / Radau weights: the basis on the collocation points only
        basis = np.poly1d([1.0])
        for r in np.delete(tau, j):
            basis *= np.poly1d([1.0, -r]) / (tau[j] - r)
        B[j] = basis.integ()(1.0)
    return tau, C, D, B


def oscillator_errors(y: float, degree: int, scheme: str) -> tuple[float, float]:
    """Per-interval errors of the collocation scheme on an undamped oscillator x' = i omega x, y = omega h.

    Returns (relative frequency error |arg R(iy) - y| / y, amplitude loss 1 - |R(iy)|) of the scheme's
    stability function R (one interval). Gauss-Legendre points lose no amplitude; Radau points damp, so a
    Radau mesh that under-resolves a mode lets the optimiser believe its vibration dies out.
    """
    tau, C, D, _ = collocation_tables(degree, scheme)
    z = 1j * y
    X = np.linalg.solve(C[1:, :].T - z * np.eye(degree), -C[0, :])
    R = D[0] + D[1:] @ X
    return abs(np.angle(R) - y) / y, 1.0 - abs(R)


def intervals_for(omegas, T: float, degree: int, scheme: str, phase_tol: float = 1e-2,
                  K_min: int = 60, K_max: int = 400) -> int | None:
    """Smallest K (a multiple of 10 in [K_min, K_max]; None if there is none) on which every angular frequency in
    ``omegas`` [rad/s] accumulates at most ``phase_tol`` of phase plus relative amplitude error over T [s]:
    omega T (ferr + loss) of ``oscillator_errors`` at y = omega T / K (and y < 2.5, inside one branch of arg)."""
    def resolved(K: int) -> bool:
        return all(w * T / K < 2.5 and w * T * sum(oscillator_errors(w * T / K, degree, scheme)) <= phase_tol
                   for w in omegas)
    return next((K for K in range(K_min, K_max + 1, 10) if resolved(K)), None)


IPOPT_OPTIONS = {"print_level": 0, "sb": "yes", "tol": 1e-8, "max_iter": 500, "linear_solver": "mumps",
                 "mumps_pivtol": 1e-3}
"""Ipopt's options for the slew NLP. mumps_pivtol 1e-3 (Ipopt's default 1e-6 pivots for sparsity): with the
default, MUMPS's inertia count on these KKT systems was unreliable, Ipopt regularised the Hessian by ~1e-4 at
every iteration and crept (em-Ke0.2, 3 modes, 45 deg in 4 s: not converged in 240 s; lab-link 73 iterations);
pivoting for stability solves every case of scripts/bench_solvers_presets.py in 3-17 iterations."""


@dataclass(frozen=True)
class Options:
    """Structure options of a transcription (part of the cache key)."""

    K: int = 100
    degree: int = 3
    scheme: str = "radau"
    hold: str = "linear"
    free_time: bool = False
    worst_case: bool = False          # robust objective: worst sample (epigraph) instead of the mean
    state_bounds: bool = False        # rows for |theta_dot| and |tip deflection| at every point
    compiled: bool | str = "auto"     # stage derivatives as compiled C: True, False, "auto" (ocp.stagewise)


@dataclass
class CollocationSolution:
    """A solved transcription, unscaled (SI units).

    t (K+1,) knot times [s]; x (S, K+1, nx) states at the knots of each sample; t_colloc (K, d) collocation
    times; x_colloc (S, K, d, nx); u_knots: input values at the knots (K+1,) for the linear hold, per
    interval (K,) for zoh; u_colloc (K, d) input at the collocation points; current_colloc (S, K, d) and
    current_knots (S, K+1) [A] (NaN for a torque drive); vibration_energy (S,) [J] at T; objective (-);
    signal: the exported DriveSignal (same hold as transcribed); stats: solver, status, iterations,
    solve_time_s, fallback note.
    """

    T: float
    theta_T: float
    t: np.ndarray
    x: np.ndarray
    t_colloc: np.ndarray
    x_colloc: np.ndarray
    u_knots: np.ndarray
    u_colloc: np.ndarray
    current_knots: np.ndarray
    current_colloc: np.ndarray
    vibration_energy: np.ndarray
    objective: float
    signal: DriveSignal
    solver: str
    status: str
    iterations: int
    solve_time_s: float
    note: str = ""
    w_opt: np.ndarray | None = field(default=None, repr=False)


def _current_expr(model: Model, x, u, p):
    if "current" not in model.output_names:
        return None
    return model.output(x, u, p)[model.output_index("current")]


class Transcription:
    """The NLP of a rest-to-rest slew for a tuple of sample models sharing one input; see the module docstring.

    Build with ``transcribe`` (cached). ``solve`` takes the numbers of one request.
    """

    def __init__(self, models: tuple[Model, ...], opts: Options):
        self.models, self.opts = models, opts
        m0 = models[0]
        if m0.scene.drive.kind == "angle":
            raise InputError("optimal slews need a torque or voltage drive (an angle drive prescribes the hub)")
        for m in models[1:]:
            if m.state_names != m0.state_names or m.scene.drive.kind != m0.scene.drive.kind:
                raise InputError("robust samples must share state names and drive kind")
        self.state_names = m0.state_names
        self.nx, self.S = m0.nx, len(models)
        self.np = m0.p.size
        self.voltage = m0.scene.drive.kind == "voltage"
        self.has_current_state = "current" in self.state_names
        self.K, self.d = opts.K, opts.degree
        self.tau, self.C, self.D, self.B = collocation_tables(opts.degree, opts.scheme)
        self.h = 1.0 / opts.K
        self._build()
        self._solvers: dict = {}

    # ---- layout -------------------------------------------------------------------------------------
    def _build(self):
        o, S, nx, d = self.opts, self.S, self.nx, self.d
        self.i_u = S * nx                              # the input-memory entry of z
        self.i_du = S * nx + 1                         # the previous increment (kink penalty)
        self.i_int = S * nx + 2                        # the integral of the input so far (the rest angle)
        nz = S * nx + 3
        self.i_T = nz if o.free_time else None
        nz += 1 if o.free_time else 0
        self.i_eta = nz if (o.worst_case and S > 1) else None
        nz += 1 if self.i_eta is not None else 0
        self.nz = nz
        self.nw = 1 + S * d * nx
        # NLP parameters: T (T_ref for free time), theta_T, p of every sample, x scales, u_scale, i_scale,
        # E_ref, w_vib, w_smooth, w_copper, w_time, w_kink, the tip/theta_dot scales, the interval h = 1/K (a
        # parameter, so that the stage code does not depend on K) and the objective scale
        self.n_par = 2 + S * self.np + nx + 12
        z, w, zn, P = (ca.SX.sym("z", nz), ca.SX.sym("w", self.nw), ca.SX.sym("zn", nz),
                       ca.SX.sym("P", self.n_par))
        T, theta_T, ps, xs, us, iscale, Eref, wv, ws, wc, wt, wk, tipscale, thdscale, h, _ = self._unpack(P)
        T_eff = T * z[self.i_T] if o.free_time else T
        # input at the collocation points
        if o.hold == "linear":
            u_pts = [z[self.i_u] + self.tau[j] * w[0] for j in range(d)]
            u_knot = z[self.i_u]
            u_next = z[self.i_u] + w[0]
        else:
            u_pts = [w[0]] * d
            u_knot = w[0]
            u_next = w[0]
        du = u_next - z[self.i_u]                      # this interval's increment (linear) / jump (zoh)
        smooth = du ** 2 / h
        kink = (du - z[self.i_du]) ** 2 / h ** 3
        gap, coll, path = [], [], []
        copper = 0
        for s, m in enumerate(self.models):
            xk = z[s * nx:(s + 1) * nx]
            Xc = [w[1 + (s * d + j) * nx: 1 + (s * d + j + 1) * nx] for j in range(d)]
            pts = [xk] + Xc
            p = ps[s]
            # knot rows: current at the knot (input = the knot value / zoh value)
            for j in range(d):
                xdot = m.ode(xs * Xc[j], us * u_pts[j], p)
                lhs = sum(self.C[r, j] * pts[r] for r in range(d + 1))
                coll.append(lhs - h * T_eff * xdot / xs)
            gap.append(zn[s * nx:(s + 1) * nx] - sum(self.D[r] * pts[r] for r in range(d + 1)))
            for j in range(-1, d):
                xj, uj = (xk, u_knot) if j < 0 else (Xc[j], u_pts[j])
                cur = _current_expr(m, xs * xj, us * uj, p) if self.voltage else None
                if cur is not None:
                    path.append(cur / iscale)
                    if j >= 0:
                        copper = copper + h * self.B[j] * (cur / iscale) ** 2
                if o.state_bounds:
                    path.append(xs[m.index("theta_dot")] * xj[m.index("theta_dot")] / thdscale)
                    path.append(m.output(xs * xj, us * uj, p)[m.output_index("tip_deflection")] / tipscale)
            if s == 0 and o.hold == "linear":
                path += [u_pts[j] for j in range(d)]   # the input at the collocation points (knots: bounds)
        gap.append(zn[self.i_u] - u_next)
        gap.append(zn[self.i_du] - du)
        gap.append(zn[self.i_int] - z[self.i_int] - h * (u_knot + u_next) / 2 if o.hold == "linear"
                   else zn[self.i_int] - z[self.i_int] - h * w[0])       # exact: the input is linear / constant
        if o.free_time:
            gap.append(zn[self.i_T] - z[self.i_T])
        if self.i_eta is not None:
            gap.append(zn[self.i_eta] - z[self.i_eta])
        self.n_gap, self.n_coll, self.n_path = nz, S * d * nx, len(path)
        g = ca.vertcat(*gap, *coll, *path)
        f_scale = P[self.n_par - 1]
        L = f_scale * (ws * smooth + wk * kink + wc * copper)
        self.stage = ca.Function("stage", [z, w, zn, P], [g, L], ["z", "w", "zn", "P"], ["g", "L"],
                                 {"cse": True})
        # terminal: vibration energy of every sample
        E = []
        for s, m in enumerate(self.models):
            xK = xs * z[s * nx:(s + 1) * nx]
            measure = "vibration_energy" if s == 0 else "energy"
            E.append(m.output(xK, ca.SX(np.zeros(m.nu)), ps[s])[m.output_index(measure)] / Eref)
        # a rigid arm has no flexible momentum: its rest angle is theta(T) already (the row would duplicate it)
        self.n_rest = 0 if self.models[0].n_modes == 0 else 1
        gK = ca.vertcat(*[self._rest_row(z, T_eff, theta_T, ps[0], xs, us)][:self.n_rest])
        if self.i_eta is not None:
            gK = ca.vertcat(gK, *[z[self.i_eta] - e for e in E])   # eta - E_s >= 0
            LK = wv * z[self.i_eta]
        else:
            LK = wv * sum(E) / S
        # the last kink: to the zero input after T (linear: u_K = 0 is a bound; zoh: the jump from u_{K-1} to 0)
        du_after = 0.0 if o.hold == "linear" else -z[self.i_u]
        LK = LK + wk * (du_after - z[self.i_du]) ** 2 / h ** 3
        if o.free_time:
            LK = LK + wt * z[self.i_T]
        self.n_term = gK.numel()
        self.terminal = ca.Function("terminal", [z, P], [gK, f_scale * LK, ca.vertcat(*E) * Eref], ["z", "P"],
                                    ["g", "L", "E"], {"cse": True})
        # the NLP, stage by stage, with stage-wise (optionally compiled) derivatives
        K = self.K
        self.nlp, self.derivatives = stagewise_nlp(self.stage, self.terminal, K, compiled=o.compiled)
        rows = np.r_[np.ones(self.n_gap + self.n_coll, bool), np.zeros(self.n_path, bool)]
        self.equality = np.r_[np.tile(rows, K), np.ones(self.n_rest, bool),
                              np.zeros(self.n_term - self.n_rest, bool)].tolist()
        self.n_var = K * (nz + self.nw) + nz

    def _rest_row(self, z, T_eff, theta_T, p, xs, us):
        """Where the hub comes to rest, minus theta_T, scaled (a terminal equality row of a flexible arm). The hub
        angle is cyclic, so the rest angle is exact in the input alone (spec §9 property 2): theta_rest = k_t
        int V dt / (R_a B + k_t k_e) for a voltage drive, int tau dt / B for a torque drive (with B = 0 the
        rest-to-rest condition is int tau dt = 0). The integral of the piecewise-linear (or constant) input is exact
        on the mesh. With theta(T) = theta_T and theta_dot(T) = 0 the row asks that no angular momentum is left in
        the arm's vibration (M_theta_q q_dot = 0), which the vibration energy alone does not pin: on em-Ke0.2,
        whose hub time constant is 56 s, a 1e-5 rad/s error of the hub rate at T coasts 5.6e-4 rad."""
        P = dict(zip(PARAM_NAMES, ca.vertsplit(p)))
        integral = T_eff * us * z[self.i_int]                  # int u dt [V s or N m s]
        th = self.state_names.index("theta")
        if self.voltage:
            k_t, k_e = P["gear_ratio"] * P["efficiency"] * P["K_m"], P["gear_ratio"] * P["K_b"]
            return (k_t * integral / (P["R_a"] * P["B"] + k_t * k_e) - theta_T) / xs[th]
        return (integral - theta_T * P["B"]) / (us * T_eff)

    def _unpack(self, P):
        S, npar, nx = self.S, self.np, self.nx
        T, theta_T = P[0], P[1]
        ps = [P[2 + s * npar: 2 + (s + 1) * npar] for s in range(S)]
        o = 2 + S * npar
        xs = P[o:o + nx]
        rest = [P[o + nx + k] for k in range(12)]
        return (T, theta_T, ps, xs, *rest)

    # ---- solver -------------------------------------------------------------------------------------
    def solver(self, name: str, options: dict | None = None) -> ca.Function:
        """The nlpsol of this transcription for ``name`` ("ipopt" or "fatrop"), cached per options."""
        key = (name, repr(sorted((options or {}).items())))
        if key not in self._solvers:
            if name not in self.derivatives:
                raise InputError(f"solver = {name!r}: must be ipopt or fatrop")
            opts = {"print_time": False, "expand": False, "cache": self.derivatives[name]}
            if name == "ipopt":
                ipopt = {**IPOPT_OPTIONS, **(options or {})}
                opts["ipopt"] = ipopt
            else:
                fat = {"print_level": 0, "tol": 1e-8, "max_iter": 500}
                fat.update(options or {})
                opts.update({"structure_detection": "auto", "equality": self.equality, "fatrop": fat})
            self._solvers[key] = ca.nlpsol(f"slew_{name}", name, self.nlp, opts)
        return self._solvers[key]

    def parameters(self, T, theta_T, ps, xscale, u_scale, i_scale, E_ref, weights, tip_scale=1.0,
                   thd_scale=1.0) -> np.ndarray:
        w = {"vib": 1.0, "smooth": 1e-3, "copper": 0.0, "time": 1.0, "kink": 0.0, **(weights or {})}
        return np.r_[T, theta_T, np.concatenate([np.asarray(p, float) for p in ps]), xscale, u_scale, i_scale,
                     E_ref, w["vib"], w["smooth"], w["copper"], w["time"], w["kink"], tip_scale, thd_scale, self.h,
                     1.0 if self.opts.free_time else FIXED_TIME_OBJECTIVE_SCALE]

    def bounds(self, theta_T, xscale, u_scale, i_scale, umax, imax, thd_max=None, tip_max=None,
               thd_scale=1.0, tip_scale=1.0, T_bounds=None):
        """lbx, ubx, lbg, ubg in scaled units."""
        K, nz, nw, nx, S = self.K, self.nz, self.nw, self.nx, self.S
        inf = np.inf
        lbx = np.full(self.n_var, -inf)
        ubx = np.full(self.n_var, inf)
        ulim = inf if umax is None else umax / u_scale
        ilim = inf if imax is None else imax / i_scale
        th, thd = self.state_names.index("theta"), self.state_names.index("theta_dot")
        for k in range(K + 1):
            o = k * (nz + nw)
            if self.opts.hold == "linear":
                lbx[o + self.i_u], ubx[o + self.i_u] = -ulim, ulim
            if k < K:
                lbx[o + nz], ubx[o + nz] = (-inf, inf) if self.opts.hold == "linear" else (-ulim, ulim)
            if self.opts.free_time:
                lo, hi = T_bounds
                lbx[o + self.i_T], ubx[o + self.i_T] = lo, hi
        # initial rest at theta = 0
        lbx[:S * nx] = ubx[:S * nx] = 0.0
        lbx[self.i_u] = ubx[self.i_u] = 0.0   # the drive starts from 0 (linear: no jump at t = 0)
        lbx[self.i_int] = ubx[self.i_int] = 0.0
        lbx[self.i_du] = ubx[self.i_du] = 0.0  # ... at rest (the first increment is a kink from zero slope)
        # terminal: hub at rest at theta_T, current 0, input 0 (linear hold)
        o = K * (nz + nw)
        lbx[o + th] = ubx[o + th] = theta_T / xscale[th]   # signed; the nominal sample only (module docstring)
        lbx[o + thd] = ubx[o + thd] = 0.0
        if self.has_current_state:
            ci = self.state_names.index("current")
            lbx[o + ci] = ubx[o + ci] = 0.0
        if self.opts.hold == "linear":
            lbx[o + self.i_u] = ubx[o + self.i_u] = 0.0
        # path rows
        per = []
        for s in range(S):
            for j in range(-1, self.d):
                if self.voltage and "current" in self.models[s].output_names:
                    per.append(ilim)
                if self.opts.state_bounds:
                    per.append(inf if thd_max is None else thd_max / thd_scale)
                    per.append(inf if tip_max is None else tip_max / tip_scale)
            if s == 0 and self.opts.hold == "linear":
                per += [ulim] * self.d
        per = np.array(per, float)
        stage_lb = np.r_[np.zeros(self.n_gap + self.n_coll), -per]
        stage_ub = np.r_[np.zeros(self.n_gap + self.n_coll), per]
        lbg = np.r_[np.tile(stage_lb, K), np.zeros(self.n_term)]
        ubg = np.r_[np.tile(stage_ub, K), np.zeros(self.n_rest), np.full(self.n_term - self.n_rest, inf)]
        return lbx, ubx, lbg, ubg

    def pack_guess(self, x_knots, x_colloc, u_knots, T_guess=1.0, eta=1.0) -> np.ndarray:
        """Scaled initial guess from scaled x_knots (S, K+1, nx), x_colloc (S, K, d, nx) and u_knots (K+1,)
        (linear) or (K,) (zoh)."""
        K, nz, nw, nx, S, d = self.K, self.nz, self.nw, self.nx, self.S, self.d
        v = np.zeros(self.n_var)
        for k in range(K + 1):
            o = k * (nz + nw)
            for s in range(S):
                v[o + s * nx:o + (s + 1) * nx] = x_knots[s, k]
            if self.opts.hold == "linear":
                v[o + self.i_u] = u_knots[k]
                v[o + self.i_du] = u_knots[k] - u_knots[k - 1] if k > 0 else 0.0
                if k < K:
                    v[o + nz] = u_knots[k + 1] - u_knots[k]
            else:
                v[o + self.i_u] = u_knots[k - 1] if k > 0 else 0.0
                v[o + self.i_du] = u_knots[k - 1] - (u_knots[k - 2] if k > 1 else 0.0) if k > 0 else 0.0
                if k < K:
                    v[o + nz] = u_knots[k]
            if k > 0:
                step = (u_knots[k - 1] + u_knots[k]) / 2 if self.opts.hold == "linear" else u_knots[k - 1]
                v[o + self.i_int] = v[o - nz - nw + self.i_int] + self.h * step
            if self.opts.free_time:
                v[o + self.i_T] = T_guess
            if self.i_eta is not None:
                v[o + self.i_eta] = eta
            if k < K:
                for s in range(S):
                    for j in range(d):
                        a = o + nz + 1 + (s * d + j) * nx
                        v[a:a + nx] = x_colloc[s, k, j]
        return v

    def unpack(self, v: np.ndarray):
        """Scaled (x_knots (S,K+1,nx), x_colloc (S,K,d,nx), u_knots, T~ or None)."""
        K, nz, nw, nx, S, d = self.K, self.nz, self.nw, self.nx, self.S, self.d
        W = v[:K * (nz + nw)].reshape(K, nz + nw)
        zK = v[K * (nz + nw):]
        Z = np.vstack([W[:, :nz], zK])
        xk = np.stack([Z[:, s * nx:(s + 1) * nx] for s in range(S)])
        xc = np.stack([np.stack([W[:, nz + 1 + (s * d + j) * nx: nz + 1 + (s * d + j + 1) * nx]
                                 for j in range(d)], axis=1) for s in range(S)])
        if self.opts.hold == "linear":
            u = Z[:, self.i_u]
        else:
            u = W[:, nz]
        Tt = Z[0, self.i_T] if self.opts.free_time else None
        return xk, xc, u, Tt

    def solve(self, *, T, theta_T, ps, xscale, u_scale, i_scale, E_ref, guess, umax=None, imax=None,
              weights=None, solver="ipopt", solver_options=None, time_cap=None, thd_max=None, tip_max=None,
              T_bounds=None) -> CollocationSolution:
        """Solve for one request; ``T`` [s] (the reference time for free time, with ``T_bounds`` = (lo, hi)
        in units of T), ``theta_T`` [rad], ``ps`` one parameter vector per sample, ``xscale`` (nx,),
        ``u_scale`` [V or N m], ``i_scale`` [A], ``E_ref`` [J], ``guess`` from ``pack_guess``, limits umax
        [V or N m] and imax [A] (None: none), optional |theta_dot| [rad/s] and |tip| [m] bounds.

        ``solver``: "ipopt" or "fatrop"; fatrop with ``time_cap`` [s] runs in a forked process that is
        stopped at the cap; when fatrop fails, is stopped or its process dies, Ipopt solves from the same guess
        (the solution's ``note`` says which).
        Raises SolverFailed unless the solver reports full convergence ("Solve_Succeeded"; Ipopt's
        "Solved_To_Acceptable_Level" is a failure here, and a fatrop run that ends so is re-solved by Ipopt).
        """
        tip_scale = max(abs(tip_max), 1e-12) if tip_max else 1.0
        thd_scale = max(abs(thd_max), 1e-12) if thd_max else 1.0
        P = self.parameters(T, theta_T, ps, xscale, u_scale, i_scale, E_ref, weights, tip_scale, thd_scale)
        lbx, ubx, lbg, ubg = self.bounds(theta_T, xscale, u_scale, i_scale, umax, imax, thd_max, tip_max,
                                         thd_scale, tip_scale, T_bounds)
        args = dict(x0=np.clip(guess, lbx, ubx), p=P, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        note = ""
        start = time.perf_counter()
        if solver == "fatrop":
            fatrop = self.solver("fatrop", solver_options)
            why = []
            out = (_run(fatrop, args) if time_cap is None
                   else call_with_time_cap(lambda: _run(fatrop, args), time_cap, on_stop=why.append))
            if out is None:
                note = f"fatrop's process {why[0]}; solved by Ipopt instead"
            elif not out["success"]:
                note = f"fatrop failed ({out['status']}); solved by Ipopt instead"
            if note:
                solver = "ipopt"
                out = _run(self.solver("ipopt"), args)
        else:
            out = _run(self.solver(solver, solver_options), args)
        elapsed = time.perf_counter() - start
        if not out["success"]:
            raise SolverFailed(f"{solver} did not solve the slew NLP (K = {self.K}, degree {self.d})",
                               out["status"], out["iterations"])
        return self._solution(out["x"], float(out["f"]) / P[-1], P, T, theta_T, ps, xscale, u_scale, solver,
                              out["status"], out["iterations"], elapsed, note)

    def _solution(self, v, f, P, T, theta_T, ps, xscale, u_scale, solver, status, iters, elapsed, note):
        xk, xc, u, Tt = self.unpack(v)
        T_act = T * Tt if Tt is not None else T
        K, d = self.K, self.d
        t = np.linspace(0.0, T_act, K + 1)
        tc = (np.arange(K)[:, None] + self.tau[None, :]) * (T_act / K)
        x_knots, x_coll = xk * xscale, xc * xscale
        u_phys = u * u_scale
        if self.opts.hold == "linear":
            u_coll = u_phys[:-1, None] + self.tau[None, :] * np.diff(u_phys)[:, None]
            signal = DriveSignal(t, u_phys[:, None], hold="linear", names=self.models[0].input_names)
            u_k = u_phys
        else:
            u_coll = np.repeat(u_phys[:, None], d, axis=1)
            signal = DriveSignal(np.r_[t[:-1], t[-1]], np.r_[u_phys, 0.0][:, None], hold="zoh",
                                 names=self.models[0].input_names)
            u_k = np.r_[u_phys, 0.0]
        cur_c = np.full((self.S, K, d), np.nan)
        cur_k = np.full((self.S, K + 1), np.nan)
        E = np.zeros(self.S)
        for s, m in enumerate(self.models):
            if self.voltage:
                ci = m.output_index("current")
                yc = np.array(m.output.map(K * d)(x_coll[s].reshape(-1, self.nx).T, u_coll.reshape(1, -1), ps[s]))
                cur_c[s] = yc[ci].reshape(K, d)
                yk = np.array(m.output.map(K + 1)(x_knots[s].T, u_k.reshape(1, -1), ps[s]))
                cur_k[s] = yk[ci]
            E[s] = float(m.output(x_knots[s, -1], np.zeros(m.nu), ps[s])[m.output_index("vibration_energy")])
        return CollocationSolution(T_act, theta_T, t, x_knots, tc, x_coll, u_phys, u_coll, cur_k, cur_c, E, f,
                                   signal, solver, status, iters, elapsed, note, v)


def _run(S: ca.Function, args: dict) -> dict:
    try:
        res = S(**args)
    except RuntimeError as exc:
        st = S.stats()
        return {"success": False, "status": st.get("return_status", str(exc).splitlines()[-1][:200]),
                "iterations": int(st.get("iter_count", 0) or 0), "x": None, "f": np.nan}
    st = S.stats()
    status = str(st.get("return_status", "?"))
    if st.get("success", False) and status == "0":     # fatrop reports its success as return status 0
        status = "Solve_Succeeded"
    # only full convergence is success: CasADi also flags Ipopt's Solved_To_Acceptable_Level (a looser
    # tolerance met for 15 iterations) as success, which is kept as its own, failing, status
    return {"success": status == "Solve_Succeeded", "status": status,
            "iterations": int(st.get("iter_count", 0) or 0), "x": np.array(res["x"]).ravel(),
            "f": float(res["f"])}


def call_with_time_cap(fn, cap: float, on_stop=None):
    """``fn()`` run in a forked child process (the fork shares fn's state; only the result is pickled back, through
    a pipe); an exception of ``fn`` is raised again here. None if the child did not return within ``cap`` [s] of
    wall time (it is then killed) or died first (a signal, a non-zero exit): ``on_stop(reason)`` is then called
    with "was stopped at the <cap> s time cap" or "died (signal N)" / "died (exit status N)".

    Plain ``os.fork``, not ``multiprocessing``: it works in daemonic processes (Dask workers). The child is always
    reaped, also when this call is interrupted. Forking a multi-threaded process (a Dask worker) could leave the
    child waiting on a lock another thread held; the cap bounds that too."""
    for stream in (sys.stdout, sys.stderr):      # else what is buffered is written by the child too
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 (a closed or odd stream must not stop the solve)
            pass
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:                                 # the child: never returns
        code = 1
        try:
            os.close(read_fd)
            try:
                payload = pickle.dumps((True, fn()))
            except Exception as exc:  # noqa: BLE001 (raised again in the parent)
                # a builtin exception travels as it is; any other as a RuntimeError naming it (its unpickling, e.g.
                # an __init__ taking other arguments than exc.args, cannot be relied on)
                builtin = type(exc).__module__ == "builtins"
                payload = pickle.dumps((False, exc if builtin else RuntimeError(f"{type(exc).__name__}: {exc}")))
            with open(write_fd, "wb") as pipe:
                pipe.write(payload)
            code = 0
        finally:
            for stream in (sys.stdout, sys.stderr):
                try:
                    stream.flush()
                except Exception:  # noqa: BLE001
                    pass
            os._exit(code)
    os.close(write_fd)
    chunks, deadline, status = [], time.monotonic() + cap, None
    try:
        while True:                              # read until EOF (the child closed the pipe) or the deadline
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([read_fd], [], [], left)[0]:
                os.kill(pid, signal.SIGKILL)
                chunks = None
                break
            chunk = os.read(read_fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
        status = os.waitpid(pid, 0)[1]
    finally:
        os.close(read_fd)
        if status is None:                       # interrupted: do not leave the child running or a zombie
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
    if chunks is None:
        reason = f"was stopped at the {cap:g} s time cap"
    elif os.WIFSIGNALED(status):
        reason = f"died (signal {os.WTERMSIG(status)})"
    elif os.WEXITSTATUS(status) != 0 or not chunks:
        reason = f"died (exit status {os.WEXITSTATUS(status)})"
    else:
        ok, value = pickle.loads(b"".join(chunks))
        if not ok:
            raise value
        return value
    if on_stop is not None:
        on_stop(reason)
    return None


@functools.lru_cache(maxsize=32)
def _cached(keys: tuple, opts: Options, models_id: tuple) -> Transcription:
    return Transcription(_MODELS[models_id], opts)


_MODELS: dict = {}


def transcribe(models, opts: Options) -> Transcription:
    """The (cached) transcription of ``models`` (one Model or a sequence of sample Models) with ``opts``.

    The cache key is the models' structure (``model.dynamics.structure_key``) and ``opts``: scenes that differ
    only in parameters of ``p`` share one built NLP.
    """
    models = (models,) if isinstance(models, Model) else tuple(models)
    keys = tuple(structure_key(m.scene) for m in models)
    _MODELS.setdefault(keys, models)
    return _cached(keys, opts, keys)
