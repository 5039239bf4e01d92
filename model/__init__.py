"""flexarm physics: scenes, assumed modes, Lagrangian dynamics as CasADi Functions, simulation. Nothing here
optimises. The names below are the package's API (``from model import load_scene, build_model, simulate``); the
submodules hold the rest."""

from .analysis import coupled_frequencies, describe, drive_modes, first_frequency_hz
from .batch import simulate_batch
from .dynamics import Model, build_model
from .errors import FlexarmError, InfeasibleSlew, InputError, SceneError, SimulationFailed, SolverFailed
from .scene import Scene, load_scene, preset_names, scene_to_dict
from .simulate import DriveSignal, Trajectory, simulate

__all__ = ["Scene", "load_scene", "preset_names", "scene_to_dict", "Model", "build_model", "DriveSignal",
           "Trajectory", "simulate", "simulate_batch", "coupled_frequencies", "drive_modes", "first_frequency_hz",
           "describe", "FlexarmError", "InputError", "SceneError", "SimulationFailed", "SolverFailed",
           "InfeasibleSlew"]
