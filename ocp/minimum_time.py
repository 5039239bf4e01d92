"""Minimum-time slews of one arm: the free-time collocation NLP (``minimum_time_slew``) and the rigid-body bound
under the same limits (``rigid_minimum_time``). A robust minimum-time slew (one input for a band of arms) is a
search over fixed-time robust slews instead: ``ocp.slew.verified_minimum_time``."""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

from model.dynamics import build_model
from model.errors import InputError
from model.scene import Scene
from ocp.collocation import CollocationSolution, default_intervals, solve
from ocp.inverse import resolve_limits, shortest_feasible_time
from ocp.slew_setup import optimisation_scene, rigid_reference
from ocp.transcription import Options, SlewRequest, transcribe

log = logging.getLogger(__name__)
"""Progress of the solves (INFO): ``flexarm slew`` shows it on stderr with the elapsed time."""


@dataclass(frozen=True, eq=False)
class MinimumTime:
    """A minimum-time slew: T [s], the collocation solution and its signal, solver stats."""

    T: float
    solution: CollocationSolution
    scene: Scene

    @property
    def signal(self):
        """The drive (``model.simulate.DriveSignal``), exactly the transcribed input."""
        return self.solution.signal


def rigid_minimum_time(scene: Scene, theta_T: float, vmax, imax, K: int = 400) -> float | None:
    """Rigid-body minimum slew time [s] under the limits (collocation on the RIGID model); None without limits.

    It converges as 1/K from above (the piecewise-linear voltage ramps the current up, over and down within an
    interval each): em-Ke0.2, pi/4 at 24 V / 10 A: 1.777 s at K = 60, 1.746 (120), 1.730 (240), 1.7246 (400),
    against 1.7159 s for the exact current-limited bang-bang (the voltage limit does not bind there)."""
    if vmax is None and imax is None:
        return None
    return _rigid_minimum_time(scene, theta_T, vmax, imax, K)


@functools.lru_cache(maxsize=64)
def _rigid_minimum_time(scene: Scene, theta_T: float, vmax, imax, K: int) -> float:
    rigid = scene.with_model(rigid=True)
    return minimum_time_slew(rigid, theta_T, vmax, imax, K=K, degree=3, scheme="radau", solver="ipopt",
                             electrical="keep", zero_vibration=False).T


def minimum_time_slew(scene: Scene, theta_T: float, vmax, imax, *, K: int | None = None, degree: int = 3,
                      scheme: str = "legendre", electrical: str = "auto", zero_vibration: bool = True,
                      T_guess: float | None = None, solver: str = "auto",
                      compiled: bool | str = "auto") -> MinimumTime:
    """The shortest T [s] reaching theta_T at rest under |V| <= vmax, |i| <= imax, with (zero_vibration) the
    vibration energy at T driven to zero (weight 1e4 on E(T)/E_ref). K default: ``default_intervals`` at the
    cycloidal shortest time (the first mode alone was not enough: em-Ke0.2 at 24 V / 10 A reached T = 1.76 s
    with 93 um re-simulated but 1.7 mm on the high-fidelity scene). ``compiled`` as in ``ocp.slew.optimal_slew``.
    Verify the result (``ocp.verify.verify``, or ``ocp.slew.verified_minimum_time``)."""
    vmax, imax = resolve_limits(scene, vmax, imax)
    if vmax is None and imax is None:
        raise InputError("a minimum-time slew needs vmax or imax")
    if T_guess is None:
        T_guess = shortest_feasible_time(scene, "cycloidal", theta_T, vmax, imax)
    if K is None:
        K = default_intervals(scene, T_guess, degree, scheme)
    opt_scene, _ = optimisation_scene(scene, T_guess, K, electrical)
    model = build_model(opt_scene)
    log.info(f"minimum-time slew: building the NLP (K = {K}, degree {degree})")
    tr = transcribe(model, Options(K=K, degree=degree, scheme=scheme, hold="linear", free_time=True,
                                   compiled=compiled))
    request = SlewRequest(T_guess, theta_T, vmax, imax, T_bounds=(0.05, 2.0))
    ref = rigid_reference((model,), request, tr)
    guess = tr.pack_guess(ref.xk, ref.xc, ref.u, T_guess=1.0)
    w = {"vib": 1e4 if zero_vibration else 0.0, "smooth": 1e-6, "copper": 0.0, "time": 1.0}
    sol = solve(tr, request, ref.scaling, [model.p], guess, w, solver)
    log.info(f"minimum-time slew: T = {sol.T:.4g} s ({sol.solver} {sol.status}, {sol.iterations} iterations)")
    return MinimumTime(sol.T, sol, scene)
