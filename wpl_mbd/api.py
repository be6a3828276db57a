"""The Python API: load a scenario or system file, run it, get its record, analyze it (docs/python-api.md).

::

    from wpl_mbd import api

    sim = api.load("paper-sim")                        # a scenario name, a scenario file or a system file
    result = api.run(sim, method="proposed", iterations=2)
    result["robot.pos_y_m"], result.to_pandas(), result.iterations, result.metrics
    report = api.analyze("models/paper-experiment.toml")

A thin layer over what the commands call (``wpl-mbd simulate``, ``wpl-mbd analyze``): the same
checks (a bad file, key or value is a :class:`~wpl_mbd.errors.ConfigError` naming them), the same
runs, the same metrics; with ``out`` the same run folder as ``wpl-mbd simulate --out``.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import ConfigError
from .learning import METHOD_NAMES

if TYPE_CHECKING:
    import pandas

    from .assembly import BuiltSystem, MethodRun
    from .config.scenario import Scenario
    from .config.system_file import SystemFile

__all__ = ["LoadedScenario", "LoadedSystem", "Result", "analyze", "load", "run"]

#: ``iterations`` accepted by :func:`run` (as ``--iterations``).
ITERATIONS_RANGE = (1, 1000)


@dataclass(frozen=True)
class LoadedScenario:
    """A validated scenario file: the plain-Python system of Section IV (controller, ideal robot, spring human)."""

    path: Path
    scenario: Scenario = field(repr=False)
    kind = "scenario"

    @property
    def name(self) -> str:
        return self.scenario.scenario.name

    @property
    def iterations(self) -> int:
        """The scenario's ``scenario.iterations``."""
        return self.scenario.scenario.iterations


@dataclass(frozen=True)
class LoadedSystem:
    """A validated system file with its scenario, built once to check it (as ``wpl-mbd check``); each run builds
    it anew. ``method`` and ``iterations`` are the file's (None without a controller)."""

    path: Path
    spec: SystemFile = field(repr=False)
    scenario: Scenario | None = field(repr=False)
    method: str | None
    iterations: int | None
    kind = "system"

    @property
    def name(self) -> str:
        return self.spec.system.name

    @property
    def has_controller(self) -> bool:
        return self.method is not None

    def build(self, method: str | None = None, iterations: int | None = None) -> BuiltSystem:
        """A fresh runnable system (``wpl_mbd.assembly.BuiltSystem``: components, connections, master)."""
        from .assembly import load_system

        return load_system(self.path, method=method, iterations=iterations)


Loaded = LoadedScenario | LoadedSystem


@dataclass(repr=False)
class Result:
    """What one run produced, kept when it stopped early (``error``).

    ``signals``: every recorded signal by its time-series name (``time_s``, ``component.output``; the unit is
    the name's last part), one float64 array each. ``records``: the learner's summary per finished iteration
    (the lines of ``iterations-<method>.jsonl``). ``metrics``: the method's entry of ``metrics.json`` (None
    without a controller); ``iterations`` its per-iteration rows. ``text``: FMU String outputs by name.
    """

    name: str
    method: str | None
    signals: dict[str, np.ndarray]
    records: list[dict]
    metrics: dict | None
    steps: int
    error: str | None
    out: Path | None = None
    text: dict[str, list] = field(default_factory=dict)

    @property
    def columns(self) -> list[str]:
        return list(self.signals)

    @property
    def iterations(self) -> list[dict]:
        """Per finished iteration: ``iteration``, ``force_function``, ``mean_path_error_m``, ... (docs/outputs.md)."""
        return list(self.metrics["iterations"]) if self.metrics else []

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no recorded signal {name!r}; the signals are {self.columns}") from None

    def __len__(self) -> int:
        return len(self.signals["time_s"])

    def __repr__(self) -> str:
        return (
            f"Result(name={self.name!r}, method={self.method!r}, samples={len(self)}, signals={len(self.signals)}, "
            f"iterations={len(self.records)}, error={self.error!r}, out={self.out!r})"
        )

    def to_pandas(self) -> pandas.DataFrame:
        """The signals as a DataFrame, one column per signal in the time series' order (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError(
                "Result.to_pandas needs the package 'pandas': pip install pandas (or wpl-mbd[pandas])"
            ) from exc
        return pd.DataFrame(self.signals)


def load(path_or_name: str | os.PathLike[str]) -> Loaded:
    """A scenario (a name in ``models/`` like ``"paper-sim"``, or a file) or a system file, validated and checked.

    The kind is read from the file's content (``[scenario]`` or ``[system]``); a bad file is a ConfigError
    naming the file, the key, the value and what is allowed."""
    from .assembly import load_system
    from .config.scenario import load_scenario, resolve_scenario, scenario_or_system

    name = os.fspath(path_or_name)
    path = resolve_scenario(name)
    if scenario_or_system(name) == "scenario":
        return LoadedScenario(path, load_scenario(path))
    built = load_system(path)
    has_controller = built.controller is not None
    return LoadedSystem(
        path,
        built.spec,
        built.scenario,
        built.method if has_controller else None,
        built.iterations if has_controller else None,
    )


def _loaded(loaded: str | os.PathLike[str] | Loaded) -> Loaded:
    return loaded if isinstance(loaded, (LoadedScenario, LoadedSystem)) else load(loaded)


def _check_arguments(loaded: Loaded, method: str | None, iterations: int | None, max_steps: int | None) -> None:
    file = str(loaded.path)
    if max_steps is not None and (type(max_steps) is not int or max_steps < 1):
        raise ConfigError(file, "max_steps", max_steps, "must be an integer >= 1")
    if isinstance(loaded, LoadedSystem) and not loaded.has_controller:
        for key, value in (("method", method), ("iterations", iterations)):
            if value is not None:
                raise ConfigError(
                    file, key, value, "the system has no controller (it runs to system.stop_time_s): leave it None"
                )
        return
    if method is None and isinstance(loaded, LoadedScenario):
        raise ConfigError(file, "method", None, f"required for a scenario file: one of {', '.join(METHOD_NAMES)}")
    if method is not None and method not in METHOD_NAMES:
        raise ConfigError(file, "method", method, f"must be one of {', '.join(METHOD_NAMES)}")
    lo, hi = ITERATIONS_RANGE
    if iterations is not None and (type(iterations) is not int or not lo <= iterations <= hi):
        raise ConfigError(file, "iterations", iterations, f"must be an integer in [{lo}, {hi}]")


def run(
    loaded: str | os.PathLike[str] | Loaded,
    method: str | None = None,
    iterations: int | None = None,
    out: str | os.PathLike[str] | None = None,
    *,
    progress: bool = False,
    overwrite: bool = False,
    max_steps: int | None = None,
) -> Result:
    """Run a loaded file (or a path or scenario name, loaded first) as ``wpl-mbd simulate`` does.

    ``method``: required for a scenario, overrides a system file's; ``iterations``: overrides the file's (1 to
    1000). ``out``: also write the run folder ``wpl-mbd simulate --out`` writes (``overwrite`` clears one that
    holds another run); without it nothing is written. ``max_steps``: as ``--max-steps`` (a run expected to be
    longer is a ConfigError). A run that stops early (a component's error, an interrupt) returns what it
    recorded, with ``error`` set and a RuntimeWarning."""
    loaded = _loaded(loaded)
    _check_arguments(loaded, method, iterations, max_steps)
    command = ["wpl_mbd.api.run", str(loaded.path), f"method={method}", f"iterations={iterations}"]
    if isinstance(loaded, LoadedScenario):
        assert method is not None  # _check_arguments
        result = _run_scenario(loaded, method, iterations, out, progress, overwrite, max_steps, command)
    else:
        result = _run_system(loaded, method, iterations, out, progress, overwrite, max_steps, command)
    if result.error:
        warnings.warn(
            f"{result.name} ({result.method or 'signals'}) stopped early: {result.error}; the record up to then is kept",
            RuntimeWarning,
            stacklevel=2,
        )
    return result


def _run_scenario(loaded, method, iterations, out, progress, overwrite, max_steps, command) -> Result:
    from .assembly import build_system
    from .assembly import max_steps as step_bound
    from .assembly.budget import check_budget, scenario_budget
    from .assembly.prerun import record_bytes, warn_if_divergent
    from .report.metrics import method_metrics
    from .reproduce import run_methods

    scenario = loaded.scenario
    if iterations is not None:
        meta = scenario.scenario.model_copy(update={"iterations": iterations})
        scenario = scenario.model_copy(update={"scenario": meta})
    check_budget(scenario_budget(scenario, str(loaded.path)), max_steps)
    warn_if_divergent(scenario, method)
    if out is None:
        (mrun,) = run_methods(scenario, (method,), progress=progress).values()
        return _result(loaded.name, mrun, method_metrics(scenario, mrun), None)
    from .report.session import RunSession

    outputs = build_system(scenario, method)[0].components.values()
    columns = 1 + sum(len(c.description.outputs) for c in outputs)
    config = {"scenario": scenario.model_dump(mode="json"), "methods": [method]}
    with RunSession.open(
        out,
        command,
        "scenario",
        config,
        inputs=[loaded.path],
        overwrite=overwrite,
        estimate_bytes=record_bytes(step_bound(scenario), columns),
    ) as session:
        (mrun,) = run_methods(scenario, (method,), progress=progress, session=session).values()
        metrics = session.close(mrun.error)
    return _result(loaded.name, mrun, metrics[method], Path(out))


def _run_system(loaded, method, iterations, out, progress, overwrite, max_steps, command) -> Result:
    from .assembly.budget import built_budget, check_budget
    from .assembly.prerun import record_bytes, system_config, warn_if_divergent
    from .config.system_file import load_system_file
    from .progress import Progress
    from .report.metrics import method_metrics
    from .report.results import write_text_signals

    built = loaded.build(method, iterations)
    check_budget(built_budget(built), max_steps)
    controller = built.controller is not None
    if controller:
        human = built.spec.components.get("human")
        k = human.parameters.get("stiffness_N_per_m") if human is not None else None
        warn_if_divergent(built.scenario, built.method, float(k) if isinstance(k, (int, float)) else None)

    def run_it(recording=None) -> MethodRun:
        if not controller:  # no learning loop: the signals to stop_time_s
            return built.run(recording=recording)
        with Progress.of(progress).iterations(built.iterations, loaded.name) as bar:
            return built.run(progress=bar.run(built.method, built.iterations), recording=recording)

    if out is None:
        mrun = run_it()
        return _result(
            loaded.name, mrun, method_metrics(built.scenario, mrun) if controller else None, None, controller
        )
    from .report.session import RunSession

    out = Path(out)
    _, scenario_file = load_system_file(loaded.path)
    fmus = [c.info.path for c in built.system.components.values() if hasattr(c, "info")]
    columns = 1 + sum(len(c.description.outputs) for c in built.system.components.values())
    rows = built._steps() // built.spec.system.record_every_steps + 2
    with RunSession.open(
        out,
        command,
        "system" if controller else "signals",
        system_config(built),
        inputs=[loaded.path, *([scenario_file] if scenario_file else []), *fmus],
        overwrite=overwrite,
        estimate_bytes=record_bytes(rows, columns),
    ) as session:
        mrun = run_it(session.recording(built.method if controller else None))
        write_text_signals(mrun, out)
        if controller:
            session.method_done(mrun)
        else:
            session.method_done(mrun, None)  # run.json's "signals" entry
        metrics = session.close(mrun.error)
    return _result(loaded.name, mrun, metrics[built.method] if controller else None, out, controller)


def _result(name: str, mrun: MethodRun, metrics: dict | None, out: Path | None, controller: bool = True) -> Result:
    from .runs.recording import record_to_json

    rec = mrun.recorder
    array = rec.as_array()
    text = mrun.text_recorder
    return Result(
        name=name,
        method=mrun.method if controller else None,
        signals={c: array[:, i] for i, c in enumerate(rec.columns)},
        records=[record_to_json(r) for r in mrun.records],
        metrics=metrics,
        steps=mrun.steps,
        error=mrun.error,
        out=out,
        text={c: text[c] for c in text.columns} if text is not None and len(text) else {},
    )


def analyze(loaded: str | os.PathLike[str] | Loaded, out: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """The analysis ``wpl-mbd analyze`` computes (its ``analysis.json``, with floats, ``math.inf`` and arrays as
    computed): of a scenario, or of a system file from its components' values. ``out``: also keep
    ``report.md``, ``analysis.json`` and the figures there (default: none kept)."""
    from .analysis.report import analyze as analyze_params

    loaded = _loaded(loaded)
    if isinstance(loaded, LoadedSystem):
        from .analysis.from_system_file import system_analysis_params

        params, _, _ = system_analysis_params(loaded.path)
    else:
        from .analysis.from_scenario import analysis_params

        params = analysis_params(loaded.scenario)
    if out is not None:
        return analyze_params(params, Path(out))
    with tempfile.TemporaryDirectory(prefix="wpl-mbd-analysis-") as tmp:
        return analyze_params(params, tmp)
