"""flexarm design and optimisation on top of ``model``: profiles, inverse dynamics, shaping, verification,
optimal slews, studies, identification, CLI. The names below are the package's API (``from ocp import
optimal_slew, verify``); the submodules hold the rest."""

from .baselines import BASELINES, baselines
from .comparison import compare_slews
from .identify import identify
from .identify_fields import parse_fields
from .inverse import rigid_design, shortest_feasible_time
from .measurements import Measurements, simulated_measurements
from .profiles import PROFILE_KINDS, make_profile
from .shaping import SHAPERS, make_shaper, shaped_profile
from .minimum_time import minimum_time_slew
from .slew import optimal_slew, verified_minimum_time
from .slew_result import SlewResult
from .study import load_study
from .study_results import read_results
from .study_run import run_study
from .bands import insensitivity, verify_band
from .verify import Verification, high_fidelity, verify

__all__ = ["make_profile", "PROFILE_KINDS", "rigid_design", "shortest_feasible_time", "make_shaper",
           "shaped_profile", "SHAPERS", "baselines", "BASELINES", "verify", "Verification", "high_fidelity",
           "verify_band", "insensitivity", "optimal_slew", "SlewResult", "minimum_time_slew", "verified_minimum_time",
           "compare_slews", "load_study", "run_study", "read_results", "identify", "parse_fields", "Measurements",
           "simulated_measurements"]
