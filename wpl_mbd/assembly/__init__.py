"""Building runnable systems: from a scenario file (the plain-Python parts) or from a system file
(FMUs, DART, Python models in slots), and running them with their record kept on failure.

``from_scenario``: controller + ideal robot + spring human of a scenario (Section IV).
``from_system_file``: the slot fillers of ``models/systems/*.toml`` with the scenario bindings.
``run``: the master loop and :class:`MethodRun`, what a run produced.
"""

from .from_scenario import build_system, make_controller, run_method
from .from_system_file import BuiltSystem, load_system, scenario_bindings, with_parameters
from .run import MethodRun, max_steps, run_master, sources_of

__all__ = [
    "BuiltSystem",
    "MethodRun",
    "build_system",
    "load_system",
    "make_controller",
    "max_steps",
    "run_master",
    "run_method",
    "scenario_bindings",
    "sources_of",
    "with_parameters",
]
