"""One collocation point of one robust sample as Functions: its collocation rows, path rows and copper loss.

The slew NLP (``ocp.transcription``) is built from instances of these Functions, one a point (and one a knot for
the path rows there) of every sample and stage; ``ocp.stagewise`` differentiates each once. They depend on the
model's structure and the transcription's options only, not on K, the degree or the number of samples.

Collocation rows in implicit form (the default): the accelerations are collocated as M0^-1 (M(q) a - f)
(``Model.mechanics``; M0 the mass matrix at rest) instead of a - M(q)^-1 f: the same roots, and their second
derivatives, which the Lagrangian's Hessian needs, cost about half (no inverse of M(q) to differentiate).
"""

from __future__ import annotations

import casadi as ca

from model.dynamics import Model


def point_functions(model: Model, free_time: bool, state_bounds: bool,
                    implicit: bool) -> tuple[ca.Function, ca.Function, tuple[str, ...]]:
    """(point, knot, kinds) of a sample model's structure.

    ``point(v, q) -> (rows, L)``: one collocation point's rows (the collocation rows, then its path rows) and copper
    loss, v = [x~ (nx), l~ (nx): the derivative of the scaled state polynomial there times h, u~, (T~ of a free
    time)], q = [the copper weight, h T [s], xscale (nx), u_scale, i_scale, thd_scale, tip_scale, p (np)];
    ``knot([x~, u~], q[2:]) -> (path rows, 0)``; ``kinds`` the bound of each path row ("imax" for the current of a
    voltage drive, then "thd_max" and "tip_max" with ``state_bounds``)."""
    nx = model.nx
    x, lhs, u = ca.SX.sym("x", nx), ca.SX.sym("l", nx), ca.SX.sym("u")
    t_free = ca.SX.sym("T_rel") if free_time else ca.SX(1)
    weight, hT = ca.SX.sym("copper_weight"), ca.SX.sym("hT")
    xs, us, i_scale, thd_scale, tip_scale = (ca.SX.sym("xscale", nx), ca.SX.sym("u_scale"), ca.SX.sym("i_scale"),
                                             ca.SX.sym("thd_scale"), ca.SX.sym("tip_scale"))
    p = ca.SX.sym("p", model.p.size)
    q_knot = ca.vertcat(xs, us, i_scale, thd_scale, tip_scale, p)
    has_current = model.scene.drive.kind == "voltage" and "current" in model.output_names
    cur = model.output(xs * x, us * u, p)[model.output_index("current")] if has_current else None
    path, kinds = [], []
    if cur is not None:
        path.append(cur / i_scale)
        kinds.append("imax")
    if state_bounds:
        path += [xs[model.index("theta_dot")] * x[model.index("theta_dot")] / thd_scale,
                 model.output(xs * x, us * u, p)[model.output_index("tip_deflection")] / tip_scale]
        kinds += ["thd_max", "tip_max"]
    knot = ca.Function("knot", [ca.vertcat(x, u), q_knot], [ca.vertcat(*path), ca.SX(0)])
    coll = collocation_rows(model, lhs, xs, x, us * u, p, hT * t_free, implicit)
    copper = weight * (cur / i_scale) ** 2 if cur is not None else ca.SX(0)
    v = ca.vertcat(x, lhs, u, t_free) if free_time else ca.vertcat(x, lhs, u)
    point = ca.Function("point", [v, ca.vertcat(weight, hT, q_knot)], [ca.vertcat(coll, *path), copper])
    return point, knot, tuple(kinds)


def collocation_rows(model: Model, lhs, xs, x, u, p, hT, implicit: bool) -> ca.SX:
    """The collocation rows (nx,) at one point: lhs (nx,) the scaled state polynomial's derivative there times the
    interval (d x~/d tau h), x (nx,) the scaled state, xs (nx,) its scale, u the physical input, hT = h T [s].

    Explicit: lhs - hT ode(x) / xs. Implicit (``implicit`` and ``Model.mechanics``): the acceleration rows are
    M0^-1 (M(q) a - hT f) / xs with a = xs lhs (the physical rate times hT): M0^-1 M(q) times the explicit rows
    (the same roots), close to them where q is small, and polynomial where the model is."""
    xdot = model.ode(xs * x, u, p)
    rows = lhs - hT * xdot / xs
    if not (implicit and model.mechanics is not None):
        return rows
    acc = [model.index("theta_dot")] + [model.index(f"q{k + 1}_dot") for k in range(model.n_modes)]
    M, f = model.mechanics(xs * x, u, p)
    M0 = model.linearization(p)[0]
    mech = ca.solve(M0, ca.mtimes(M, xs[acc] * lhs[acc]) - hT * f) / xs[acc]
    return ca.vertcat(*[mech[acc.index(i)] if i in acc else rows[i] for i in range(model.nx)])
