"""The NLP of a rest-to-rest slew: direct collocation of the scene's own dynamics Function ``model.ode``.

The transcription (``transcribe``) is built ONCE per model structure, K, degree, scheme and hold, and cached;
every physical number (a ``SlewRequest``: slew time T [s], angle theta_T [rad], limits; the parameter vector
``p`` of each sample; a ``Scaling``; the weights) is an NLP parameter or a bound, so a new slew re-solves the
same NLP. The parameter vector is laid out by name (``ParameterLayout``). (Somewhat over the house's ~450
lines on purpose: the rows, their bounds and the layout are one job, kept together so that each row is written
once with its bounds.)

Scaled variables (tilde): tau = t/T in [0, 1] on K equal intervals of length h = 1/K; x = S x~ with
S = diag(``Scaling.xscale``): theta by |theta_T|, theta_dot by |theta_T|/T, the current by imax (else its peak),
and every q_i and q_i_dot by its own peak |.| on the rigid cycloidal design (``ocp.slew_setup.rigid_reference``),
at least 1e-3 of the largest of its kind; the input by u_scale, the current rows by i_scale, so
dx~/dtau = T S^-1 ode(S x~, u_scale u~, p).

Input parameterisation, exactly what the exported ``DriveSignal`` holds:

* ``hold="linear"``: one value per interval boundary, linear in between. The knot value v~_k is a STATE of
  stage k and the increment s~_k = v~_{k+1} - v~_k a control, so the input at collocation point tau_j of
  interval k is v~_k + tau_j s~_k (exact linear interpolation) and the stage structure stays intact.
* ``hold="zoh"``: one value u~_k per interval (a control); the previous value is carried as a state so that
  the jump penalty stays stage-wise.

Layout (fatrop's stage structure): variables ``[z_0, w_0, z_1, w_1, ..., z_K]`` with the stage state
z_k = [x~ of every sample, v~_k (linear) or u~_{k-1} (zoh), the previous increment s~_{k-1} (linear) or jump
u~_{k-1} - u~_{k-2} (zoh) for the kink penalty, the input's integral so far, (T~ for free time), (eta, the
epigraph variable of a worst-case objective)] and the stage control w_k = [s~_k or u~_k, collocation states of
every sample]; constraints per stage in order: the gap z_{k+1} - F(z_k, w_k) = 0 (x_{k+1} enters with
coefficient +1), then the collocation equations and the path rows of stage k; last, the terminal rows of stage K.
Each row is emitted once with the kind of its bounds (``EQ``, ``NONNEG`` or the name of the limit that bounds
it), from which ``bounds`` and fatrop's equality flags are read.
Rest at theta = 0 at t = 0 (input starting from 0 with a zero previous increment: a voltage jump at 0 would
excite the electrical pole the mesh does not resolve) and the hub at rest at theta_T at T (theta_dot = 0,
current 0, input 0 for the linear hold) are bounds on z_0 and z_K; where the hub comes to rest is also a
terminal equality on the input's exact integral (``Transcription._rest_row``, carried as a stage state), so the
re-simulated hub rests at theta_T whatever the transcription's error.

Robust samples share the input. Only the nominal sample (the first) is bound to rest at theta_T: rest bounds on
every sample would be near-duplicate rows (the samples' hub angles answer the input almost identically), and that
degenerate NLP failed (em-Ke0.2, EI +-10 %, K = 60: fatrop failed, Ipopt Error_In_Step_Computation after 336
iterations). Each sample of a flexible arm counts its residual in place of the vibration energy:
x_s(T)' F_s x_s(T), F_s the squared L2 norm of the tip deflection over [T, 2T] of the sample linearised at rest
(``model.analysis.residual_gramian``; the window a verification measures), over R_ref = 1/2 y_peak^2 T, y_peak
the rigid design's peak tip deflection on the nominal (so a residual of amplitude a counts ~ (a / y_peak)^2, as
E(T) / E_ref does). On a sample of another inertia the hub still moves at T and brakes through the motor
afterwards; the residual counts what that braking excites, and no more. The whole mechanical energy at T, which
it replaced, counted that motion as vibration, and the worst-case optimum traded the nominal's residual against
it (em-Ke0.2 in 2.2 s, payload.mass 0..0.1 kg: 22 % of the rigid residual, at the nominal; BENCHMARKS.md). A rigid
arm's samples count their whole mechanical energy at T (the nominal: its vibration energy, zero).

Path rows (each a scaled value, +-inf when its limit is None): the input and the current at every collocation
point and at every knot, optionally theta_dot and tip deflection there.

Objective (dimensionless, documented weights)::

    w_vib * E(T) / E_ref          vibration_energy output at T (U + 1/2 q_dot' M_qq q_dot) [J] over E_ref [J]
                                   (robust: each sample's residual, above), mean over samples, or the worst one
                                   via an epigraph variable
  + w_smooth * int_0^1 (du~/dtau)^2 dtau     (linear hold: sum s~_k^2 / h; zoh: sum of squared jumps / h)
  + w_kink * int_0^1 (d^2u~/dtau^2)^2 dtau  (sum over the knots of (s~_k - s~_{k-1})^2 / h^3, the kinks from
                                              rest at 0 and to the zero input after T included; zoh: of the
                                              jumps' differences)
  + w_copper * int_0^1 (i / i_scale)^2 dtau  (Gauss weights of the collocation points; R_a i^2 in units of
                                              R_a i_scale^2)
  + w_time * T / T_ref                        (free time only)

times the objective scale (FIXED_TIME_OBJECTIVE_SCALE for a fixed time, 1 for free time).

A stage is built from blocks (``ocp.stagewise``): one Function for a collocation point of a sample (its
collocation rows, in implicit form by default (``Options.implicit``), path rows and copper loss:
``ocp.collocation_point``), one for the path rows at a knot, and the stage's own linear rows and input penalties;
the NLP's derivatives are taken block by block (optionally compiled, one library per model structure that serves
every K, degree and sample count); ``ocp.collocation.solve`` solves it.
"""

from __future__ import annotations

import functools
from collections import OrderedDict
from dataclasses import dataclass

import casadi as ca
import numpy as np

from model import motor
from model.dynamics import PARAM_NAMES, Model
from model.errors import InputError

from .collocation import collocation_tables
from .collocation_point import point_functions
from .stagewise import Block, Stage, stagewise_nlp

FIXED_TIME_OBJECTIVE_SCALE = 1e3
"""Factor on a fixed-time objective handed to the solver: a good slew leaves 1e-6..1e-5 of E_ref, and with an
objective that small Ipopt's stopping test (scaled dual infeasibility) stalls at "acceptable" after hundreds of
iterations (em-Ke0.2, K = 100: 270 iterations unscaled, 12 with the factor, same optimum). Reported objectives
are unscaled."""
HOLDS = ("linear", "zoh")
EQ, NONNEG = "= 0", ">= 0"
"""Row kinds besides a limit's name: an equality row (0 = row) and a one-sided row (row >= 0)."""
CACHE_SIZE = 32
"""Most transcriptions kept by ``transcribe`` (least recently used dropped first)."""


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
    implicit: bool = True             # collocate M(q) a = f where the model has it (``Model.mechanics``)


@dataclass(frozen=True)
class SlewRequest:
    """The numbers of one slew: ``T`` [s] (the reference time of a free-time slew, whose T lies in
    ``T_bounds`` = (lo, hi) x T), ``theta_T`` [rad], and the limits (None: none): |input| <= ``umax`` [V, or N m
    for a torque drive], |current| <= ``imax`` [A], |theta_dot| <= ``thd_max`` [rad/s], |tip| <= ``tip_max`` [m]."""

    T: float
    theta_T: float
    umax: float | None = None
    imax: float | None = None
    thd_max: float | None = None
    tip_max: float | None = None
    T_bounds: tuple[float, float] | None = None

    @property
    def thd_scale(self) -> float:
        """The scale [rad/s] of the theta_dot rows: the limit itself (1 without one)."""
        return max(abs(self.thd_max), 1e-12) if self.thd_max else 1.0

    @property
    def tip_scale(self) -> float:
        """The scale [m] of the tip rows: the limit itself (1 without one)."""
        return max(abs(self.tip_max), 1e-12) if self.tip_max else 1.0


@dataclass(frozen=True, eq=False)
class Scaling:
    """x = xscale x~ (xscale (nx,), SI units of each state), input = u_scale u~ [V or N m], the current rows in
    units of i_scale [A], the vibration energy in units of E_ref [J] (see the module docstring); a robust slew of a
    flexible arm's ``residual_forms`` (S, nx, nx): F_s / R_ref of every sample (module docstring) in SI state
    units, None where the objective has none (one sample, a rigid arm)."""

    xscale: np.ndarray
    u_scale: float
    i_scale: float
    E_ref: float
    residual_forms: np.ndarray | None = None


@dataclass(frozen=True)
class ParameterLayout:
    """Named slices of the NLP parameter vector P (``size``,): ``unpack`` names the pieces of a (symbolic) P,
    ``pack`` assembles a numeric P from the same names; built once per transcription."""

    slices: tuple[tuple[str, slice], ...]
    size: int

    @classmethod
    def of(cls, sizes) -> ParameterLayout:
        """The layout of consecutive (name, length) entries."""
        slices, start = [], 0
        for name, n in sizes:
            slices.append((name, slice(start, start + n)))
            start += n
        return cls(tuple(slices), start)

    def unpack(self, P) -> dict:
        """{name: P[its slice]}, a length-1 entry as the element P[i]."""
        return {name: P[s.start] if s.stop - s.start == 1 else P[s] for name, s in self.slices}

    def pack(self, **values) -> np.ndarray:
        """P (size,) from one value (a number or an array of its length) per name of the layout."""
        names = {name for name, _ in self.slices}
        if set(values) != names:
            raise ValueError(f"parameters: missing {sorted(names - set(values))}, "
                             f"unknown {sorted(set(values) - names)}")
        P = np.empty(self.size)
        for name, s in self.slices:
            P[s] = values[name]
        return P


def _rows(rows) -> tuple[ca.SX, tuple[str, ...]]:
    """The column of the (expression, kind) ``rows`` and the kind of each of its scalar rows."""
    return ca.vertcat(*[e for e, _ in rows]), tuple(kind for e, kind in rows for _ in range(e.numel()))


class Transcription:
    """The NLP of a rest-to-rest slew for a tuple of sample models sharing one input; see the module docstring.

    Build with ``transcribe`` (cached); ``ocp.collocation.solve`` solves it for one request.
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
        self.counts_residuals = self.S > 1 and m0.n_modes > 0     # the robust objective (module docstring)
        self.voltage = m0.scene.drive.kind == "voltage"
        self.has_current_state = "current" in self.state_names
        self.K, self.d = opts.K, opts.degree
        self.tau, self.C, self.D, self.B = collocation_tables(opts.degree, opts.scheme)
        self.h = 1.0 / opts.K
        # the interval h = 1/K is a parameter, so that the stage code does not depend on K
        self.layout = ParameterLayout.of(
            [("T", 1), ("theta_T", 1), *[(f"p{s}", self.np) for s in range(self.S)], ("xscale", self.nx)]
            + ([("residual_forms", self.S * self.nx ** 2)] if self.counts_residuals else [])
            + [(name, 1) for name in ("u_scale", "i_scale", "E_ref", "w_vib", "w_smooth", "w_copper", "w_time",
                                      "w_kink", "tip_scale", "thd_scale", "h", "objective_scale")])
        self.n_par = self.layout.size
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
        z, w, zn, P = (ca.SX.sym("z", nz), ca.SX.sym("w", self.nw), ca.SX.sym("zn", nz),
                       ca.SX.sym("P", self.n_par))
        par = self.layout.unpack(P)
        T, theta_T, xs, us, h = par["T"], par["theta_T"], par["xscale"], par["u_scale"], par["h"]
        ps = [par[f"p{s}"] for s in range(S)]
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
        f_scale = par["objective_scale"]
        # every row as (expression, kind, source): source = (block, instance, row of the block's output)
        gap, coll, path, rest, instances = [], [], [], [], {}

        def own(row, kind):                            # a row of the stage's own block (linear rows, input rows)
            rest.append(row)
            return row, kind, ("rest", 0, len(rest) - 1)

        def instance(block, fn, v, q):                 # an instance of a point or knot block and its output rows
            instances.setdefault(block, (fn, []))[1].append((v, q))
            i = len(instances[block][1]) - 1
            g_out, L_out = fn(v, q)
            return [(g_out[r], (block, i, r)) for r in range(g_out.numel())], L_out

        L_points, functions = 0, {}
        for s, m in enumerate(self.models):
            key = m.ode                                # one block a model structure (its shared Functions)
            if key not in functions:
                functions[key] = point_functions(m, o.free_time, o.state_bounds, o.implicit)
            point, knot, kinds = functions[key]
            xk = z[s * nx:(s + 1) * nx]
            Xc = [w[1 + (s * d + j) * nx: 1 + (s * d + j + 1) * nx] for j in range(d)]
            pts = [xk] + Xc
            q_knot = ca.vertcat(xs, us, par["i_scale"], par["thd_scale"], par["tip_scale"], ps[s])
            point_paths = []
            for j in range(d):
                lhs = sum(self.C[r, j] * pts[r] for r in range(d + 1))
                v = ca.vertcat(Xc[j], lhs, u_pts[j], *([z[self.i_T]] if o.free_time else []))
                q = ca.vertcat(f_scale * par["w_copper"] * h * self.B[j], h * T, q_knot)
                out, L_j = instance(("point", key), point, v, q)
                L_points = L_points + L_j
                coll += [(row, EQ, src) for row, src in out[:nx]]
                point_paths += [(row, kind, src) for (row, src), kind in zip(out[nx:], kinds)]
            gap += [own(row, EQ) for row in ca.vertsplit(zn[s * nx:(s + 1) * nx]
                                                         - sum(self.D[r] * pts[r] for r in range(d + 1)))]
            if kinds:                                  # the knot (input = the knot / zoh value), then the points
                out, _ = instance(("knot", key), knot, ca.vertcat(xk, u_knot), q_knot)
                path += [(row, kind, src) for (row, src), kind in zip(out, kinds)]
            path += point_paths
            if s == 0 and o.hold == "linear":          # the input at the collocation points (knots: bounds)
                path += [own(u_pts[j], "umax") for j in range(d)]
        shared = [zn[self.i_u] - u_next, zn[self.i_du] - du,
                  zn[self.i_int] - z[self.i_int] - h * (u_knot + u_next) / 2 if o.hold == "linear"
                  else zn[self.i_int] - z[self.i_int] - h * w[0]]        # exact: the input is linear / constant
        if o.free_time:
            shared.append(zn[self.i_T] - z[self.i_T])
        if self.i_eta is not None:
            shared.append(zn[self.i_eta] - z[self.i_eta])
        gap += [own(row, EQ) for row in shared]
        rows = gap + coll + path
        self.stage_kinds = tuple(kind for _, kind, _ in rows)
        L_own = f_scale * (par["w_smooth"] * smooth + par["w_kink"] * kink)
        self._stage_expressions = ([z, w, zn, P], [ca.vertcat(*[e for e, _, _ in rows]), L_own + L_points])
        self.blocks = self._blocks(z, w, zn, P, rows, rest, L_own, instances)
        # terminal: the vibration energy, or every robust sample's residual (module docstring)
        E = []
        for s, m in enumerate(self.models):
            xK = xs * z[s * nx:(s + 1) * nx]
            if self.counts_residuals:
                F = ca.reshape(par["residual_forms"][s * nx * nx:(s + 1) * nx * nx], nx, nx)
                E.append(ca.bilin(F, xK, xK))
            else:
                measure = "vibration_energy" if s == 0 else "energy"
                E.append(m.output(xK, ca.SX(np.zeros(m.nu)), ps[s])[m.output_index(measure)] / par["E_ref"])
        # a rigid arm has no flexible momentum: its rest angle is theta(T) already (the row would duplicate it)
        term_rows = [] if self.models[0].n_modes == 0 else [(self._rest_row(z, T_eff, theta_T, ps[0], xs, us), EQ)]
        if self.i_eta is not None:
            term_rows += [(z[self.i_eta] - e, NONNEG) for e in E]
            LK = par["w_vib"] * z[self.i_eta]
        else:
            LK = par["w_vib"] * sum(E) / S
        # the last kink: to the zero input after T (linear: u_K = 0 is a bound; zoh: the jump from u_{K-1} to 0)
        du_after = 0.0 if o.hold == "linear" else -z[self.i_u]
        LK = LK + par["w_kink"] * (du_after - z[self.i_du]) ** 2 / h ** 3
        if o.free_time:
            LK = LK + par["w_time"] * z[self.i_T]
        gK, self.term_kinds = _rows(term_rows)
        self.terminal = ca.Function("terminal", [z, P], [gK, f_scale * LK, ca.vertcat(*E)], ["z", "P"],
                                    ["g", "L", "E"], {"cse": True})
        # the NLP, stage by stage, with stage-wise (optionally compiled) derivatives
        K = self.K
        self.nlp, self.derivatives = stagewise_nlp(self.blocks, self.terminal, K, compiled=o.compiled)
        self.equality = [kind == EQ for kind in self.stage_kinds * K + self.term_kinds]
        self.n_var = K * (nz + self.nw) + nz

    @functools.cached_property
    def stage(self) -> ca.Function:
        """One stage as a single Function ``stage(z, w, zn, P) -> (g, L)``, the blocks composed: what the NLP's
        rows and objective are, for checking its block-wise derivatives (``tests/test_stagewise.py``); built on
        first use (the NLP itself is built from the blocks, and this Function of a 34-sample stage took 7 s)."""
        inputs, outputs = self._stage_expressions
        return ca.Function("stage", inputs, outputs, ["z", "w", "zn", "P"], ["g", "L"], {"cse": True})

    def _blocks(self, z, w, zn, P, rows, rest, L_own, instances) -> Stage:
        """The stage as blocks (``ocp.stagewise``): its own rows ``rest`` (linear rows, the input at the points) and
        input penalties ``L_own`` as one instance of a Function of [z; w; zn] and P, and the ``instances`` of every
        point and knot block; ``rows`` (expression, kind, source) in the stage's order say where each row goes."""
        place = {src: i for i, (_, _, src) in enumerate(rows)}
        own = ca.Function("stage_own", [ca.vertcat(z, w, zn), P], [ca.vertcat(*rest), L_own])
        blocks = [Block(own, ca.vertcat(z, w, zn), P, np.array([[place["rest", 0, r]] for r in range(len(rest))],
                                                                 int).reshape(len(rest), 1))]
        for block, (fn, items) in instances.items():
            n_out = fn.size1_out(0)
            blocks.append(Block(fn, ca.horzcat(*[v for v, _ in items]), ca.horzcat(*[q for _, q in items]),
                                np.array([[place[block, i, r] for i in range(len(items))] for r in range(n_out)],
                                         int).reshape(n_out, len(items))))
        return Stage(z, w, zn, P, len(rows), tuple(blocks))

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
        if self.voltage:      # the hub torque k_t i = g V - c theta_dot integrates to g int V dt - c theta
            g, c = motor.resistive_coefficients(P["R_a"], motor.torque_constant(P["K_m"], P["gear_ratio"],
                                                                                P["efficiency"]),
                                                motor.emf_constant(P["K_b"], P["gear_ratio"]))
            return (g * integral / (P["B"] + c) - theta_T) / xs[th]
        return (integral - theta_T * P["B"]) / (us * T_eff)

    # ---- numbers of one request -----------------------------------------------------------------------
    def solver(self, name: str, options: dict) -> ca.Function:
        """The nlpsol of this transcription for ``name`` ("ipopt" or "fatrop") with the solver's own ``options``
        (complete: ``ocp.collocation`` adds its defaults), cached per options."""
        key = (name, repr(sorted(options.items())))
        if key not in self._solvers:
            if name not in self.derivatives:
                raise InputError(f"solver = {name!r}: must be ipopt or fatrop")
            opts = {"print_time": False, "expand": False, "cache": self.derivatives[name]}
            if name == "ipopt":
                opts["ipopt"] = dict(options)
            else:
                opts.update({"structure_detection": "auto", "equality": self.equality, "fatrop": dict(options)})
            self._solvers[key] = ca.nlpsol(f"slew_{name}", name, self.nlp, opts)
        return self._solvers[key]

    @property
    def objective_scale(self) -> float:
        """The factor on the objective handed to the solver (module docstring)."""
        return 1.0 if self.opts.free_time else FIXED_TIME_OBJECTIVE_SCALE

    def parameters(self, request: SlewRequest, scaling: Scaling, ps, weights: dict | None = None) -> np.ndarray:
        """P (n_par,) of one request; ``ps`` one parameter vector per sample, ``weights`` as in the module
        docstring (missing ones: vib 1, smooth 1e-3, copper 0, time 1, kink 0)."""
        w = {"vib": 1.0, "smooth": 1e-3, "copper": 0.0, "time": 1.0, "kink": 0.0, **(weights or {})}
        forms = {}
        if self.counts_residuals:
            if scaling.residual_forms is None or np.shape(scaling.residual_forms) != (self.S, self.nx, self.nx):
                raise ValueError(f"scaling.residual_forms: {self.S} sample(s) need shape {(self.S, self.nx, self.nx)}")
            forms["residual_forms"] = np.asarray(scaling.residual_forms, float).transpose(0, 2, 1).ravel()
        return self.layout.pack(**forms,
            T=request.T, theta_T=request.theta_T, **{f"p{s}": np.asarray(p, float) for s, p in enumerate(ps)},
            xscale=scaling.xscale, u_scale=scaling.u_scale, i_scale=scaling.i_scale, E_ref=scaling.E_ref,
            **{f"w_{k}": w[k] for k in ("vib", "smooth", "copper", "time", "kink")},
            tip_scale=request.tip_scale, thd_scale=request.thd_scale, h=self.h, objective_scale=self.objective_scale)

    def bounds(self, request: SlewRequest, scaling: Scaling):
        """lbx, ubx (n_var,), lbg, ubg in scaled units: the rows' from their kinds (module docstring)."""
        K, nz, nw, nx, S = self.K, self.nz, self.nw, self.nx, self.S
        inf = np.inf
        lbx = np.full(self.n_var, -inf)
        ubx = np.full(self.n_var, inf)
        ulim = inf if request.umax is None else request.umax / scaling.u_scale
        th, thd = self.state_names.index("theta"), self.state_names.index("theta_dot")
        for k in range(K + 1):
            o = k * (nz + nw)
            if self.opts.hold == "linear":
                lbx[o + self.i_u], ubx[o + self.i_u] = -ulim, ulim
            if k < K:
                lbx[o + nz], ubx[o + nz] = (-inf, inf) if self.opts.hold == "linear" else (-ulim, ulim)
            if self.opts.free_time:
                lo, hi = request.T_bounds
                lbx[o + self.i_T], ubx[o + self.i_T] = lo, hi
        # initial rest at theta = 0
        lbx[:S * nx] = ubx[:S * nx] = 0.0
        lbx[self.i_u] = ubx[self.i_u] = 0.0   # the drive starts from 0 (linear: no jump at t = 0)
        lbx[self.i_int] = ubx[self.i_int] = 0.0
        lbx[self.i_du] = ubx[self.i_du] = 0.0  # ... at rest (the first increment is a kink from zero slope)
        # terminal: hub at rest at theta_T, current 0, input 0 (linear hold)
        o = K * (nz + nw)
        lbx[o + th] = ubx[o + th] = request.theta_T / scaling.xscale[th]   # signed; the nominal sample only
        lbx[o + thd] = ubx[o + thd] = 0.0
        if self.has_current_state:
            ci = self.state_names.index("current")
            lbx[o + ci] = ubx[o + ci] = 0.0
        if self.opts.hold == "linear":
            lbx[o + self.i_u] = ubx[o + self.i_u] = 0.0
        # rows: |row| <= its limit scaled as the row is
        lim = {"umax": ulim, "imax": inf if request.imax is None else request.imax / scaling.i_scale,
               "thd_max": inf if request.thd_max is None else request.thd_max / request.thd_scale,
               "tip_max": inf if request.tip_max is None else request.tip_max / request.tip_scale}
        span = {EQ: (0.0, 0.0), NONNEG: (0.0, inf), **{name: (-v, v) for name, v in lim.items()}}
        stage, term = (np.array([span[kind] for kind in kinds], float).reshape(-1, 2)
                       for kinds in (self.stage_kinds, self.term_kinds))
        spans = np.vstack([np.tile(stage, (K, 1)), term])
        return lbx, ubx, spans[:, 0].copy(), spans[:, 1].copy()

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

_TRANSCRIPTIONS: OrderedDict = OrderedDict()


def transcribe(models, opts: Options) -> Transcription:
    """The (cached) transcription of ``models`` (one Model or a sequence of sample Models) with ``opts``.

    The cache key is the models' structure (their ``ode`` Functions, one a structure: ``model.dynamics``) and
    ``opts``: scenes that differ only in parameters of ``p`` share one built NLP. The CACHE_SIZE most recently used
    are kept.
    """
    models = (models,) if isinstance(models, Model) else tuple(models)
    key = (tuple(m.ode for m in models), opts)
    tr = _TRANSCRIPTIONS.pop(key, None)
    _TRANSCRIPTIONS[key] = tr = tr if tr is not None else Transcription(models, opts)
    while len(_TRANSCRIPTIONS) > CACHE_SIZE:
        _TRANSCRIPTIONS.popitem(last=False)
    return tr
