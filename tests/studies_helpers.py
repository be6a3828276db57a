"""Small study and system files for the study tests (plain-Python or spring-human FMU, 2 iterations)."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PAPER_SIM = REPO / "models" / "paper-sim.toml"
PYTHON_SYSTEM = REPO / "models" / "systems" / "paper-sim-python.toml"

CONNECTIONS = """
[[connections]]
from = "controller.ref_pos_{axis}_m"
to = "robot.ref_pos_{axis}_m"

[[connections]]
from = "controller.ref_vel_{axis}_m_per_s"
to = "robot.ref_vel_{axis}_m_per_s"

[[connections]]
from = "robot.pos_{axis}_m"
to = "human.pos_{axis}_m"

[[connections]]
from = "human.force_{axis}_N"
to = "controller.force_{axis}_N"

[[connections]]
from = "robot.pos_{axis}_m"
to = "controller.pos_{axis}_m"
"""


def fmu_system(directory: Path, human_model: str = "spring_human") -> Path:
    """paper-sim with the spring human as an FMU (``human_model``: ours or a .fmu path)."""
    path = Path(directory) / "sim-spring-fmu.toml"
    path.write_text(
        f"""
[system]
name = "sim-spring-fmu"
description = "paper-sim, spring human FMU"
scenario = "{PAPER_SIM}"
method = "proposed"
step_s = 0.04
iterations = 2

[components.controller]
kind = "python"
model = "controller"

[components.robot]
kind = "python"
model = "ideal_robot"

[components.human]
kind = "fmu"
model = "{human_model}"
parameters = {{ stiffness_N_per_m = 10.0, target_mode = 0 }}
"""
        + CONNECTIONS
    )
    return path


def write_study(directory: Path, body: str, system: Path = PYTHON_SYSTEM, name: str = "t", iterations: int = 2) -> Path:
    path = Path(directory) / f"{name}.toml"
    path.write_text(
        f"""
[study]
name = "{name}"
description = "test study"
system = "{system}"
iterations = {iterations}
metrics = ["mean_path_error_m", "max_force_N", "force_function", "waypoints_added"]
"""
        + body
    )
    return path
