"""Scenario files (``models/<name>.toml``): the path, waypoints, planner and learner parameters.

Every parameter is explicit in the file; validation names the file, key, value and range.
Values are typed as written (``config.loading``): no string or boolean becomes a number.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from ..errors import ConfigError
from ..geometry import SinusoidPath
from ..learning import AdamParams, LearningParams
from .files import read_kind
from .loading import Array, Float, Strict, validate
from .values import check_name, ordered_interval

#: A position in the task frame (m): the workspace bound keeps every derived length finite.
WORKSPACE_M = 1000.0
Position = Annotated[float, Field(ge=-WORKSPACE_M, le=WORKSPACE_M)]
Vec3 = Annotated[
    tuple[Annotated[Float, Field(ge=-WORKSPACE_M, le=WORKSPACE_M)], ...], Array, Field(min_length=3, max_length=3)
]


class ScenarioMeta(Strict):
    name: str = Field(min_length=1)
    description: str
    iterations: int = Field(ge=1, le=1000)
    seed: int = Field(ge=0)

    @field_validator("name")
    @classmethod
    def _plain_name(cls, value: str) -> str:
        return check_name(value)


class PathCfg(Strict):
    """The human's desired path: y_d = offset + amplitude sin(omega x + phase), x in [x_start, x_end]."""

    kind: Literal["sinusoid"]
    amplitude_m: Position
    omega_rad_per_m: float = Field(gt=0)
    phase_rad: float
    offset_m: Position
    x_start_m: Position
    x_end_m: Position
    plane_z_m: Position

    @model_validator(mode="after")
    def _order(self):
        if not self.x_end_m > self.x_start_m:
            raise ValueError(f"x_end_m = {self.x_end_m} must be greater than x_start_m = {self.x_start_m}")
        return self

    def geometry(self) -> SinusoidPath:
        return SinusoidPath(
            self.amplitude_m,
            self.omega_rad_per_m,
            self.phase_rad,
            self.offset_m,
            self.x_start_m,
            self.x_end_m,
            self.plane_z_m,
        )


class WaypointsCfg(Strict):
    count: int = Field(ge=2, le=100000)
    initial: Literal["straight"]
    start_m: Vec3
    end_m: Vec3

    @model_validator(mode="after")
    def _not_degenerate(self):
        if self.start_m == self.end_m:
            raise ValueError(f"start_m = end_m = {list(self.start_m)}: the straight W_0 needs two distinct end points")
        return self

    @property
    def length_m(self) -> float:
        """Length of the straight W_0 from start_m to end_m."""
        return math.dist(self.start_m, self.end_m)


class PlannerCfg(Strict):
    speed_m_per_s: float = Field(gt=0)
    path_point_spacing_m: float = Field(gt=0)
    return_speed_m_per_s: float = Field(gt=0)
    replan_from: Literal["reference", "measured"]
    # what moves the reference (docs/paper-notes.md, "Who leads"); absent: "planner", the behaviour before the key
    progress: Literal["planner", "hand_first", "hand"] = "planner"
    hand_path_point_spacing_m: float | None = Field(default=None, gt=0)  # path points per m of hand progress

    @model_validator(mode="after")
    def _hand_spacing(self):
        if self.progress != "planner" and self.hand_path_point_spacing_m is None:
            raise ValueError(f"hand_path_point_spacing_m is required with progress = {self.progress!r}")
        return self


class SimulationCfg(Strict):
    step_s: float = Field(gt=0)
    iteration_timeout_s: float = Field(gt=0)


class LearningCfg(Strict):
    threshold_N: float = Field(ge=0)  # f_tau
    replan_radius_m: float = Field(gt=0)  # R
    max_replans_per_segment: int = Field(ge=1)
    axes: Annotated[tuple[Literal["x", "y", "z"], ...], Array] = Field(min_length=1, max_length=3)

    @field_validator("axes")
    @classmethod
    def _distinct(cls, value):
        if len(set(value)) != len(value):
            raise ValueError(f"axes {list(value)} must not repeat an axis")
        return value


class AdamCfg(Strict):
    alpha_m: float = Field(gt=0, le=WORKSPACE_M)
    beta1: float = Field(ge=0, lt=1)
    beta2: float = Field(ge=0, lt=1)
    epsilon: float = Field(gt=0)
    epsilon_placement: Literal["outside", "inside"]
    moments: Literal["per_iteration", "per_update"]
    carry: Literal["mean", "last"]
    reset_each_iteration: bool


class IlcCfg(Strict):
    learning_rate_m_per_N: float = Field(gt=0)  # lambda
    force_sample: Literal["arrival", "trigger"]


class SpatialIlcCfg(Strict):
    learning_rate_m_per_N: float = Field(gt=0)
    spacing_m: float = Field(gt=0)


class HumanCfg(Strict):
    model: Literal["spring"]
    stiffness_N_per_m: float = Field(gt=0)  # K_h
    target: Literal["same_x", "nearest"]


class RobotCfg(Strict):
    model: Literal["ideal"]


class ConvergenceCfg(Strict):
    criterion: Literal["force_function_zero", "mean_path_error"]
    path_error_tolerance_m: float = Field(gt=0)


class AnalysisCfg(Strict):
    """Inputs of the formal analysis that the simulation does not need (engineering values)."""

    stiffness_interval_N_per_m: Annotated[tuple[Float, Float], Array] | None = None  # uncertain K_h: [lo, hi]
    mode: Literal["tracking", "compliant"]
    robot_mass_kg: float = Field(gt=0)  # H_e, per axis
    tracking_stiffness_N_per_m: float = Field(ge=0)
    tracking_damping_N_s_per_m: float = Field(gt=0)
    compliant_stiffness_N_per_m: float = Field(ge=0)
    compliant_damping_N_s_per_m: float = Field(gt=0)
    human_mass_kg: float = Field(gt=0)
    human_damping_N_s_per_m: float = Field(ge=0)
    sensor_sigma_N: float = Field(ge=0)
    sensor_rate_Hz: float = Field(gt=0)
    sensor_delay_s: float = Field(ge=0)

    @field_validator("stiffness_interval_N_per_m")
    @classmethod
    def _interval(cls, value):
        return ordered_interval(value)


class Scenario(Strict):
    scenario: ScenarioMeta
    path: PathCfg
    waypoints: WaypointsCfg
    planner: PlannerCfg
    simulation: SimulationCfg
    learning: LearningCfg
    adam: AdamCfg
    ilc: IlcCfg
    spatial_ilc: SpatialIlcCfg
    human: HumanCfg
    robot: RobotCfg
    convergence: ConvergenceCfg
    analysis: AnalysisCfg

    @model_validator(mode="after")
    def _sampling(self):
        """Path points at least as many as waypoints, and no step longer than the path-point spacing."""
        w, p = self.waypoints, self.planner
        points = math.floor(w.length_m / p.path_point_spacing_m * (1 + 1e-9)) + 1
        if points < w.count:
            raise ValueError(
                f"planner.path_point_spacing_m = {p.path_point_spacing_m:g} m gives {points} path points "
                f"over the {w.length_m:.6g} m of W_0, fewer than waypoints.count = {w.count}; at most "
                f"{w.length_m / (w.count - 1):.6g} m"
            )
        wavelength = 2 * math.pi / self.path.omega_rad_per_m
        if wavelength < 2 * w.length_m / (w.count - 1):
            raise ValueError(
                f"path.omega_rad_per_m = {self.path.omega_rad_per_m:g}: the path's wavelength 2 pi / omega = "
                f"{wavelength:.6g} m is shorter than two waypoint spacings ({2 * w.length_m / (w.count - 1):.6g}"
                f" m): {w.count} waypoints cannot follow it"
            )
        travel = p.speed_m_per_s * self.simulation.step_s
        if travel > p.path_point_spacing_m * (1 + 1e-9):
            raise ValueError(
                f"one step of simulation.step_s = {self.simulation.step_s:g} s at planner.speed_m_per_s = "
                f"{p.speed_m_per_s:g} m/s moves {travel:.6g} m, more than planner.path_point_spacing_m = "
                f"{p.path_point_spacing_m:g} m (path points would be a step apart, not the spacing)"
            )
        return self

    def learning_params(self) -> LearningParams:
        a = self.adam
        return LearningParams(
            threshold_N=self.learning.threshold_N,
            replan_radius_m=self.learning.replan_radius_m,
            max_replans_per_segment=self.learning.max_replans_per_segment,
            adam=AdamParams(
                a.alpha_m, a.beta1, a.beta2, a.epsilon, a.epsilon_placement, a.moments, a.carry, a.reset_each_iteration
            ),
            ilc_learning_rate_m_per_N=self.ilc.learning_rate_m_per_N,
            ilc_force_sample=self.ilc.force_sample,
            spatial_ilc_learning_rate_m_per_N=self.spatial_ilc.learning_rate_m_per_N,
            spatial_ilc_spacing_m=self.spatial_ilc.spacing_m,
            axes=tuple(self.learning.axes),
        )

    def initial_waypoints(self):
        import numpy as np

        w = self.waypoints
        k = np.linspace(0.0, 1.0, w.count)[:, None]
        return np.asarray(w.start_m) + k * (np.asarray(w.end_m) - np.asarray(w.start_m))


def models_dir() -> Path:
    """The project's ``models/`` folder."""
    return Path(__file__).resolve().parents[2] / "models"


def resolve_scenario(name_or_path: str | Path) -> Path:
    """A path as given, or ``models/<name>.toml`` for a bare scenario name."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or len(p.parts) > 1:
        return p
    return models_dir() / f"{p.name}.toml"


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario file; raises ConfigError before any work starts."""
    path = resolve_scenario(name_or_path)
    if not path.exists():
        known = sorted(f.stem for f in models_dir().glob("*.toml")) if models_dir().is_dir() else []
        raise ConfigError(
            str(path), "<file>", str(name_or_path), f"no such scenario file; scenarios in models/: {known}"
        )
    return validate(Scenario, read_kind(path, "scenario"), str(path))


def scenario_or_system(name_or_path: str | Path) -> str:
    """'scenario' or 'system': the kind of a file given where either is accepted (``wpl-mbd simulate``)."""
    from .files import file_kind

    path = resolve_scenario(name_or_path)
    if not path.exists():
        load_scenario(name_or_path)  # the error that lists the scenarios in models/
    return file_kind(path, "scenario", "system")
