"""Shared parts of the simulation benchmarks: CPU timing, scipy's solve_ivp on a model's CasADi right-hand side,
work-precision interpolation, the presets' design manoeuvres and the machine description.

Imported by ``bench_simulation.py`` and ``bench_speed_error.py`` (run as ``python scripts/<name>.py``, so this
folder is on the import path).
"""

from __future__ import annotations

import os
import platform
import time
from datetime import date

import casadi as ca
import numpy as np
import scipy
from scipy.integrate import solve_ivp

from bench_modal_convergence import DEFAULT, MANOEUVRES
from ocp.inverse import rigid_design
from ocp.profiles import make_profile


def cpu(fn, repeat: int):
    """(median CPU seconds of ``repeat`` calls of fn(), the last result)."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        times.append(time.process_time() - t0)
    return float(np.median(times)), out


def scipy_run(model, signal, method: str, rtol: float, t_out: np.ndarray, bounds) -> np.ndarray:
    """States (len(t_out), nx) from scipy's solve_ivp on the model's ``ode`` Function, segment by segment between
    the times ``bounds`` (restarting where the input kinks), atol = rtol/100; the implicit methods get the CasADi
    Jacobian of the right-hand side."""
    x, u, p = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("p", len(model.p))
    jac = ca.Function("ode_jac_x", [x, u, p], [ca.jacobian(model.ode(x, u, p), x)])
    pv = model.p

    def rhs(t, xv):
        return np.asarray(model.ode(xv, signal(t)[0], pv)).ravel()

    def jacobian(t, xv):
        return np.asarray(jac(xv, signal(t)[0], pv))

    xs, x0 = [], model.rest_state()
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        grid = t_out[(t_out >= a) & (t_out <= b)]
        kw = {} if method in ("DOP853", "RK45") else {"jac": jacobian}
        sol = solve_ivp(rhs, (a, b), x0, method=method, t_eval=grid, rtol=rtol, atol=rtol * 1e-2, **kw)
        xs.append(sol.y.T if k == 0 else sol.y.T[1:])
        x0 = sol.y[:, -1]
    return np.vstack(xs)


def interp_time(points, target_err: float) -> float | None:
    """Time at target_err on a method's (error, time) curve, log-log interpolation (None outside its range)."""
    pts = sorted((e, t) for e, t in points if e > 0)
    if len(pts) < 2:
        return None
    errs = np.log([e for e, _ in pts])
    ts = np.log([t for _, t in pts])
    le = np.log(target_err)
    if not errs.min() <= le <= errs.max():
        return None
    return float(np.exp(np.interp(le, errs, ts)))


def manoeuvre(name: str) -> tuple[float, float]:
    """(theta_T [rad], T [s]) of a preset's design slew (as in bench_modal_convergence.py)."""
    return MANOEUVRES.get(name, DEFAULT)


def design_input(scene, name: str):
    """The rigid inverse-dynamics cycloidal design signal of the preset's manoeuvre, with (theta_T, T)."""
    theta_T, T = manoeuvre(name)
    return rigid_design(scene, make_profile("cycloidal", theta_T, T)).signal, theta_T, T


def machine() -> dict:
    """Date, versions and machine of a benchmark run."""
    return {"date": str(date.today()), "python": platform.python_version(), "casadi": ca.__version__,
            "scipy": scipy.__version__, "numpy": np.__version__, "machine": platform.machine(),
            "cpus": os.cpu_count(), "load_average_at_start": os.getloadavg()}
