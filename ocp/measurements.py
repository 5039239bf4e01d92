"""Measured data of an identification: sample times, the drive and the measured columns, read from and written to
CSV (``Measurements``); data simulated as a rig would record it (``simulated_measurements``); the white-noise
level of a measured column from the data alone (``noise_estimate``)."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.errors import InputError, SceneError
from model.scene import Scene
from model.simulate import DRIVE_COLUMNS, DriveSignal, simulate

MEASURED_COLUMNS = ("theta", "theta_dot", "current", "tip_deflection")
"""Columns a data file may carry (SI units: rad, rad/s, A, m), at least one."""


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured data: sample times t [s] (n,), strictly increasing; the drive (``DriveSignal`` on t, linear
    hold); the measured ``columns`` (names from MEASURED_COLUMNS) and their ``values`` (n, len(columns)), SI."""

    t: np.ndarray
    drive: DriveSignal
    columns: tuple[str, ...]
    values: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.columns.index(name)]

    @classmethod
    def from_csv(cls, path: str | Path, drive_kind: str) -> "Measurements":
        """Read a CSV with a header row: ``t``, the drive's column (voltage or torque) and measured columns
        (other columns are ignored). Raises InputError naming the column for every defect."""
        if drive_kind == "angle":
            raise SceneError("drive.kind", drive_kind, "identification needs a voltage or torque drive")
        try:
            with open(path, newline="") as fh:
                rows = [r for r in csv.reader(fh) if r]
        except OSError as exc:
            raise InputError(f"data = {path}: {exc.strerror}") from None
        if len(rows) < 2:
            raise InputError(f"data = {path}: needs a header row and data rows")
        header = [h.strip() for h in rows[0]]
        drive = DRIVE_COLUMNS[drive_kind]
        for name in ("t",) + drive:
            if name not in header:
                raise InputError(f"{name} = (missing): a {drive_kind}-driven scene needs column {name!r} "
                                 f"(the file has {', '.join(header)})")
        measured = tuple(c for c in MEASURED_COLUMNS if c in header)
        if not measured:
            raise InputError(f"columns = {','.join(header)}: no measured column (give at least one of "
                             f"{', '.join(MEASURED_COLUMNS)})")
        names = ("t",) + drive + measured
        data = np.empty((len(rows) - 1, len(names)))
        for j, name in enumerate(names):
            col = header.index(name)
            for k, row in enumerate(rows[1:]):
                text = row[col].strip() if col < len(row) else ""
                try:
                    data[k, j] = float(text)
                except ValueError:
                    raise InputError(f"{name} = {text or '(empty)'}: not a number (data row {k + 1})") from None
                if not math.isfinite(data[k, j]):
                    raise InputError(f"{name} = {text}: not a finite number (data row {k + 1})")
        return cls.of(data[:, 0], data[:, 1:1 + len(drive)], measured, data[:, 1 + len(drive):], drive)

    def to_csv(self, path: str | Path) -> None:
        """Write t, the drive and the measured columns with a header row (the file ``from_csv`` reads)."""
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(("t",) + self.drive.names + self.columns)
            w.writerows([[f"{v:.12g}" for v in row] for row in np.column_stack([self.t, self.drive.values,
                                                                                  self.values])])

    @classmethod
    def of(cls, t, drive_values, columns, values, drive_names=("voltage",)) -> "Measurements":
        """Measurements from arrays (t (n,), drive_values (n, nu), values (n, m)), checked as from_csv checks."""
        t = np.asarray(t, dtype=float)
        if t.size < 10:
            raise InputError(f"t = ({t.size} samples): need at least 10 samples")
        steps = np.diff(t)
        if not np.all(steps > 0):
            k = int(np.flatnonzero(~(steps > 0))[0]) + 1
            raise InputError(f"t = {t[k]:g}: times must increase strictly (data row {k + 1}, after {t[k - 1]:g})")
        if t[0] != 0.0:
            raise InputError(f"t = {t[0]:g}: the data must start at t = 0 (the arm at rest there)")
        unknown = [c for c in columns if c not in MEASURED_COLUMNS]
        if unknown:
            raise InputError(f"column = {unknown[0]}: not a measurable signal ({', '.join(MEASURED_COLUMNS)})")
        values = np.asarray(values, dtype=float).reshape(t.size, len(columns))
        for name, col in zip(tuple(drive_names) + tuple(columns),
                             np.column_stack([np.asarray(drive_values, float).reshape(t.size, -1), values]).T):
            bad = np.flatnonzero(~np.isfinite(col))
            if bad.size:
                raise InputError(f"{name} = {col[bad[0]]}: not a finite number (data row {bad[0] + 1})")
        return cls(t, DriveSignal(t, drive_values, names=tuple(drive_names)), tuple(columns), values)


def simulated_measurements(scene: Scene, signal: DriveSignal, t: np.ndarray, noise: dict,
                           seed: int = 0, rtol: float = 1e-10) -> Measurements:
    """Data as a rig would record it: ``signal`` sampled at t [s] (n,) drives ``scene`` (linear between the samples,
    exactly what the data file will say), and each column of ``noise`` ({column: std}, SI) gets white Gaussian
    noise of that std. For tests, benchmarks and trying the command."""
    t = np.asarray(t, dtype=float)
    drive = DriveSignal(t, signal(t), names=signal.names)
    traj = simulate(scene, drive, float(t[-1]), t_out=t, rtol=rtol, atol=rtol * 1e-2, raise_on_failure=True)
    rng = np.random.default_rng(seed)
    columns = tuple(noise)
    values = np.column_stack([traj[c] + s * rng.standard_normal(t.size) for c, s in noise.items()])
    return Measurements.of(t, drive.values, columns, values, signal.names)


def noise_estimate(y: np.ndarray) -> float:
    """Std of white noise in a densely sampled smooth signal y (n,), from its second differences (robust MAD):
    the second difference of white noise of std s has std sqrt(6) s; the smooth signal contributes ~y'' dt^2."""
    d2 = np.diff(y, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))
