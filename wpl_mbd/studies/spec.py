"""Study files (``models/studies/*.toml``): a base system, what to vary, swaps, repetitions, metrics.

A study is the cartesian product of its factors: each ``[[vary]]`` entry (a grid, a list of
values, or a list of joint points for several keys), the ``[sample]`` (``count`` joint random
draws), and each ``[swaps.<component>]`` table (one option per case); every combination runs
``repetitions.count`` times with its own seeds. Keys name what they change:
``<component>.<parameter>`` (the system file's names), ``scenario.<section>.<key>`` (the
scenario file the system names), ``system.method``, ``system.iterations``, and
``study.<name>`` (a variable of the study only, e.g. a user's variability for ``jitter``). Validation names the
file, the key, the value and what is allowed, before any case runs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import ConfigDict, Field, field_validator, model_validator

from ..config.loading import Array, Strict, read_toml, validate
from ..config.system_file import ConnectionCfg
from ..config.values import check_name, ordered_interval
from ..errors import ConfigError

Scalar = bool | int | float | str
Point = Annotated[tuple[Scalar, ...], Array]  # joint values of several keys, a TOML array

#: Per-iteration fields of metrics.json (wpl_mbd.evaluation.metrics.iteration_metrics) a study may keep.
METRIC_FIELDS = (
    "force_function",
    "max_force_N",
    "mean_force_N",
    "mean_path_error_m",
    "max_path_error_m",
    "period_s",
    "waypoints_added",
    "waypoints_moved",
    "samples",
)
INTEGER_METRICS = ("waypoints_added", "waypoints_moved", "samples")
SYSTEM_KEYS = ("system.method", "system.iterations")


class StudyMeta(Strict):
    name: str = Field(min_length=1)
    description: str
    system: str = Field(min_length=1)  # the base system file, relative to the study file
    method: Literal["proposed", "adam", "ilc", "none"] | None = None  # default: the system's
    iterations: int | None = Field(default=None, ge=1, le=1000)  # default: the system's
    metrics: Annotated[tuple[str, ...], Array] = Field(min_length=1)
    timeseries: bool = False  # keep each case's recorded signals (timeseries/case-*.parquet)

    @field_validator("name")
    @classmethod
    def _plain_name(cls, value: str) -> str:
        return check_name(value)  # it names the default output folder results/studies/<name>

    @field_validator("metrics")
    @classmethod
    def _metrics(cls, value):
        for m in value:
            if m not in METRIC_FIELDS:
                raise ValueError(
                    f"metric {m!r} is not a per-iteration field of metrics.json; fields: {list(METRIC_FIELDS)}"
                )
        if len(set(value)) != len(value):
            raise ValueError(f"metrics {list(value)} repeat a field")
        return value


class Grid(Strict):
    start: float
    stop: float
    num: int = Field(ge=1, le=10000)
    spacing: Literal["linear", "log"]

    @model_validator(mode="after")
    def _log_positive(self):
        if self.spacing == "log" and not (self.start > 0 and self.stop > 0):
            raise ValueError(
                f"spacing 'log' needs start > 0 and stop > 0, got start = {self.start}, stop = {self.stop}"
            )
        return self

    def values(self) -> list[float]:
        import numpy as np

        f = np.geomspace if self.spacing == "log" else np.linspace
        return [float(v) for v in f(self.start, self.stop, self.num)]


class Vary(Strict):
    """One factor: ``key`` with ``values`` or a ``grid``; or ``keys`` with ``values`` = joint points."""

    key: str | None = None
    keys: Annotated[tuple[str, ...], Array] | None = None
    values: Annotated[tuple[Scalar | Point, ...], Array] | None = None
    grid: Grid | None = None
    labels: Annotated[tuple[str, ...], Array] | None = None  # names of the values/points (figures and tables)

    @model_validator(mode="before")
    @classmethod
    def _finite(cls, data):
        """inf or nan in ``values``: named with the key it is for (a value may be of any type, so the
        types' own messages would say 'must be true or false')."""
        values = data.get("values") if isinstance(data, dict) else None
        for i, v in enumerate(values if isinstance(values, list) else ()):
            for j, x in enumerate(v if isinstance(v, list) else [v]):
                if isinstance(x, float) and not math.isfinite(x):
                    keys = data.get("keys")
                    key = (
                        keys[j] if isinstance(v, list) and isinstance(keys, list) and j < len(keys) else data.get("key")
                    )
                    at = f"values.{i}.{j}" if isinstance(v, list) else f"values.{i}"
                    raise ValueError(
                        f"{at} = {x!r} (a value of {key}): not a finite number; inf and nan are not allowed"
                    )
        return data

    @model_validator(mode="after")
    def _shape(self):
        if (self.key is None) == (self.keys is None):
            raise ValueError("give exactly one of 'key' (one parameter) or 'keys' (joint points)")
        if (self.values is None) == (self.grid is None):
            raise ValueError("give exactly one of 'values' or 'grid'")
        if self.keys is not None:
            if self.grid is not None:
                raise ValueError("'keys' takes 'values' (a list of points), not a grid")
            for point in self.values:
                if not isinstance(point, tuple) or len(point) != len(self.keys):
                    raise ValueError(
                        f"every value must be a point of {len(self.keys)} values (one per key), got {point!r}"
                    )
        elif self.values is not None and any(isinstance(v, tuple) for v in self.values):
            raise ValueError("with one 'key', values are scalars (use 'keys' for joint points)")
        if self.values is not None and len(self.values) == 0:
            raise ValueError("values must not be empty")
        n = len(self.points())
        if self.labels is not None and len(self.labels) != n:
            raise ValueError(f"{len(self.labels)} labels for {n} values")
        return self

    @property
    def all_keys(self) -> tuple[str, ...]:
        if self.keys is not None:
            return self.keys
        assert self.key is not None  # _shape: exactly one of key and keys
        return (self.key,)

    def points(self) -> list[tuple]:
        if self.grid is not None:
            return [(v,) for v in self.grid.values()]
        assert self.values is not None  # _shape: exactly one of values and grid
        points: list[tuple] = []
        for v in self.values:
            if self.keys is not None:
                assert isinstance(v, tuple)  # _shape: with keys, every value is a point
                points.append(v)
            else:
                points.append((v,))
        return points


class SampleParam(Strict):
    key: str
    distribution: Literal["uniform", "normal", "log-uniform"]
    low: float | None = None  # uniform, log-uniform
    high: float | None = None
    mean: float | None = None  # normal
    std: float | None = Field(default=None, gt=0)

    @model_validator(mode="after")
    def _params(self):
        if self.distribution == "normal":
            if self.mean is None or self.std is None or self.low is not None or self.high is not None:
                raise ValueError("distribution 'normal' takes 'mean' and 'std' (and no low/high)")
        else:
            if self.low is None or self.high is None or self.mean is not None or self.std is not None:
                raise ValueError(f"distribution {self.distribution!r} takes 'low' and 'high' (and no mean/std)")
            if not self.high > self.low:
                raise ValueError(f"high = {self.high} must be greater than low = {self.low}")
            if self.distribution == "log-uniform" and not self.low > 0:
                raise ValueError(f"log-uniform needs low > 0, got {self.low}")
        return self

    def arguments(self) -> tuple[float, float]:
        """(low, high), or (mean, std) for 'normal': the pair the validator requires."""
        a, b = (self.mean, self.std) if self.distribution == "normal" else (self.low, self.high)
        assert a is not None and b is not None  # _params
        return a, b


class Sample(Strict):
    """``count`` joint random draws of ``parameters`` (numpy default_rng(seed))."""

    count: int = Field(ge=1, le=100000)
    seed: int = Field(ge=0)
    parameters: Annotated[tuple[SampleParam, ...], Array] = Field(min_length=1)

    def points(self) -> list[tuple[float, ...]]:
        import numpy as np

        rng = np.random.default_rng(self.seed)
        cols = []
        for p in self.parameters:
            a, b = p.arguments()
            if p.distribution == "uniform":
                cols.append(rng.uniform(a, b, self.count))
            elif p.distribution == "log-uniform":
                cols.append(np.exp(rng.uniform(math.log(a), math.log(b), self.count)))
            else:
                cols.append(rng.normal(a, b, self.count))
        return [tuple(float(c[i]) for c in cols) for i in range(self.count)]


class SwapOption(Strict):
    """What fills a component's slot in one option of a swap.

    ``kind`` + ``model`` (+ ``parameters``, which then replace the component's), or only
    ``parameters`` (merged into the base component's), or nothing (the base component), or
    ``remove = true``. Connections: ``drop_connections`` ("from -> to", as in the system file,
    ``{axis}`` allowed) are removed, ``add_connections`` added; removing a component removes
    every connection to or from it.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    kind: Literal["python", "fmu", "dart"] | None = None
    model: str | None = None
    parameters: dict[str, Scalar] | None = None
    remove: bool = False
    drop_connections: Annotated[tuple[str, ...], Array] = ()
    add_connections: Annotated[tuple[ConnectionCfg, ...], Array] = ()

    @model_validator(mode="after")
    def _shape(self):
        if (self.kind is None) != (self.model is None):
            raise ValueError("give 'kind' and 'model' together")
        if self.remove and (self.kind is not None or self.parameters is not None):
            raise ValueError("'remove = true' takes no kind, model or parameters")
        for text in self.drop_connections:
            src, sep, dst = text.partition("->")
            if not sep or not src.strip() or not dst.strip():
                raise ValueError(f"drop_connections entry {text!r} must be 'component.port -> component.port'")
        return self

    def dropped(self) -> tuple[tuple[str, str], ...]:
        pairs = (t.partition("->") for t in self.drop_connections)  # _shape: each is "from -> to"
        return tuple((src.strip(), dst.strip()) for src, _, dst in pairs)


class Repetitions(Strict):
    """Each repetition r gets its own values of ``seed_keys``, drawn from SeedSequence(seed, r).

    ``jitter`` maps a parameter to a ``study.<name>`` variable v: repetition r runs the value
    times (1 + v u_r), u_r uniform in [-1, 1] from the same SeedSequence (trial-to-trial
    variability of, e.g., a user's arm stiffness)."""

    count: int = Field(ge=1, le=10000)
    seed: int = Field(ge=0)
    seed_keys: Annotated[tuple[str, ...], Array] = ()
    jitter: dict[str, str] = Field(default_factory=dict)

    @field_validator("jitter")
    @classmethod
    def _jitter(cls, value):
        for key, var in value.items():
            if not var.startswith("study."):
                raise ValueError(f"jitter of {key!r}: {var!r} must name a varied 'study.<name>' variable")
        return value


class AnalysisCfg(Strict):
    """What the summary compares with the analysis: rho = |1 - lambda K_h| (Eq. 15)."""

    learning_rate_key: str = "scenario.ilc.learning_rate_m_per_N"
    stiffness_key: str = "human.stiffness_N_per_m"  # falls back to scenario.human.stiffness_N_per_m
    criterion: Literal["force_function_zero", "mean_path_error"] = "mean_path_error"
    # "human": K_h as the analysis takes it; "loop": the quasi-static stiffness the ILC sees through
    # the hand contact and a compliant robot, in series (studies.case_run.loop_stiffness)
    stiffness_model: Literal["human", "loop"] = "human"
    # the summary's path-error tolerance for prediction and measurement (default: the scenario's)
    path_error_tolerance_m: float | None = Field(default=None, gt=0)
    stiffness_interval_N_per_m: Annotated[tuple[float, float], Array] | None = None  # the robust limit lambda < 2 / hi

    @field_validator("stiffness_interval_N_per_m")
    @classmethod
    def _interval(cls, value):
        return ordered_interval(value)


class SummaryCfg(Strict):
    compare: str | None = None  # a varied key whose values become columns (e.g. system.method)
    target: dict[str, int] | None = None  # value of `compare` -> the paper's iterations to converge


class StudyFile(Strict):
    study: StudyMeta
    vary: Annotated[tuple[Vary, ...], Array] = ()
    sample: Sample | None = None
    swaps: dict[str, dict[str, SwapOption]] = Field(default_factory=dict)
    repetitions: Repetitions = Repetitions(count=1, seed=0)
    analysis: AnalysisCfg = AnalysisCfg()
    summary: SummaryCfg = SummaryCfg()

    @field_validator("swaps")
    @classmethod
    def _swaps(cls, value):
        for comp, options in value.items():
            if not options:
                raise ValueError(f"swaps.{comp} has no option")
        return value

    def sizes(self) -> list[tuple[str, int]]:
        """The number of points of each factor, and the repetitions: the study's cases are their product
        (``cases.expand``), known here without expanding anything."""
        out = [
            (f"vary[{i}]", v.grid.num if v.grid is not None else len(v.values or ())) for i, v in enumerate(self.vary)
        ]
        if self.sample is not None:
            out.append(("sample.count", self.sample.count))
        out += [(f"swaps.{comp}", len(options)) for comp, options in self.swaps.items()]
        out.append(("repetitions.count", self.repetitions.count))
        return out


def study_dir() -> Path:
    """The project's ``models/studies/`` folder."""
    from ..config.scenario import models_dir

    return models_dir() / "studies"


def resolve_study(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or len(p.parts) > 1:
        return p
    return study_dir() / f"{p.name}.toml"


def is_study_file(path: str | Path) -> bool:
    """Whether ``path`` is a readable TOML file with a ``[study]`` table (``wpl-mbd check`` takes one too)."""
    p = Path(path)
    if p.suffix != ".toml" or not p.is_file():
        return False
    try:
        return isinstance(read_toml(p).get("study"), dict)
    except ConfigError:
        return False


def load_study_file(path: str | Path, edit=None) -> tuple[StudyFile, Path]:
    """The validated study file (schema only) and the resolved path of its system file.

    ``edit(data)`` may change the parsed TOML before validation (``simulate --users``)."""
    path = resolve_study(path)
    if not path.is_file():
        known = sorted(f.stem for f in study_dir().glob("*.toml")) if study_dir().is_dir() else []
        raise ConfigError(str(path), "<file>", str(path), f"no such study file; studies in models/studies/: {known}")
    data = read_toml(path)
    spec = validate(StudyFile, edit(data) if edit else data, str(path))
    system = (path.parent / spec.study.system).resolve()
    if not system.is_file():
        raise ConfigError(str(path), "study.system", spec.study.system, f"no such system file ({system})")
    return spec, system
