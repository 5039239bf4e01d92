"""The residuals of an identification and their Jacobian (``FitProblem``): scaled unknowns z of the fitted fields ->
weighted residuals of the scene's model simulated under the measured drive, simulations counted.

Every residual is a CVODES simulation (``model.simulate.simulate``, the same model as simulation and design; rtol
1e-8) of the fitted model from rest under the measured drive (linear between its samples), sampled at the
measurement times. The Jacobian is by forward differences of whole simulations: the fields held in the model's
parameter vector p (EI, motor constants, hub inertia, damping) reuse one built Function (no rebuild), while
root.K_e and the payload change the mode shapes and rebuild the model (0.05-0.1 s for 2 modes, a cached structure
each). Chosen over CasADi's integrator sensitivities, which cost 7-10x one simulation per direction here (6 s at
1 kHz, 2 modes, measured), over a fixed-step RK4 (1 ms, smooth in the parameters, but 1.3-2.5x slower than CVODES
per run), and over multiple shooting or collocation, whose 6000-interval NLP alone is larger than the 30 s budget.
"""

from __future__ import annotations

import numpy as np

from model.scene import Scene
from model.simulate import Trajectory, simulate
from ocp.measurements import Measurements

FD_STEP = 1e-4              # forward-difference step in z of the Gauss-Newton Jacobian (relative, for log fields)


class FitProblem:
    """Residuals and Jacobians of one fit: scaled unknowns z -> weighted residuals (n m,), simulations counted."""

    def __init__(self, scene: Scene, data: Measurements, fields, rtol: float):
        self.scene, self.data, self.fields, self.rtol = scene, data, fields, rtol
        self.weights = np.ones(len(data.columns))
        self.simulations = 0
        self._cache: dict = {}

    def scene_at(self, z) -> Scene:
        s = self.scene
        for f, v in zip(self.fields, self.values(z)):
            s = s.replace(f.name, float(v))
        return s

    def values(self, z) -> np.ndarray:
        return np.array([f.value(zk) for f, zk in zip(self.fields, z)])

    def simulate(self, z) -> Trajectory:
        key = tuple(np.asarray(z, float))
        if key not in self._cache:
            d = self.data
            traj = simulate(self.scene_at(z), d.drive, float(d.t[-1]), t_out=d.t, rtol=self.rtol,
                            atol=self.rtol * 1e-2)
            if not traj.success or traj.t.size != d.t.size:
                raise SimulationFailed(traj.message)
            self.simulations += 1
            self._cache = {key: traj}       # least_squares asks for the last point's Jacobian next
        return self._cache[key]

    def predicted(self, z) -> np.ndarray:
        traj = self.simulate(z)
        return np.column_stack([traj[c] for c in self.data.columns])

    def residual(self, z) -> np.ndarray:
        try:
            return ((self.predicted(z) - self.data.values) * self.weights).ravel()
        except SimulationFailed:
            return np.full(self.data.values.size, 1e10)     # a trial step the integrator cannot follow: rejected

    def jacobian(self, z, step: float = FD_STEP, central: bool = False) -> np.ndarray:
        """d residual / dz (n m, nf) by forward (central) differences of step in z."""
        z = np.asarray(z, float)
        base = None if central else self.residual(z)
        cols = []
        for k, f in enumerate(self.fields):
            lo, hi = f.z(f.lo), f.z(f.hi)
            up = z[k] + step <= hi
            zp, zm = z.copy(), z.copy()
            if central and z[k] - step >= lo and up:
                zp[k] += step
                zm[k] -= step
                cols.append((self.residual(zp) - self.residual(zm)) / (2 * step))
            else:
                zp[k] = z[k] + step if up else z[k] - step
                r0 = self.residual(z) if base is None else base
                cols.append((self.residual(zp) - r0) / (zp[k] - z[k]))
        return np.column_stack(cols)


class SimulationFailed(Exception):
    """The integrator could not follow the fitted model at some z (its message)."""
