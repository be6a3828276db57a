"""The step budget of a run, computed before it starts: steps, recorded rows, record size.

A run with a controller is expected to take, per iteration, the longer of the straight W_0
(start_m to end_m) and the desired path at ``planner.speed_m_per_s``, and the return at
``planner.return_speed_m_per_s`` (a proposed-method run of paper-sim takes 5,147 steps against
4,544 expected: re-planning adds some); its
hard bound is the iteration timeout (``max_steps``). A run without a controller takes
``stop_time_s / step_s`` steps. A run expected to exceed the limit (``DEFAULT_MAX_STEPS``,
``--max-steps`` on the command line) is refused with these figures before any work.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config.scenario import Scenario
from ..errors import ConfigError
from .run import max_steps

#: Default limit on the expected steps of one run (about 20 h of DART at 1 kHz, 3 h of the ideal robot).
DEFAULT_MAX_STEPS = 20_000_000
#: Bytes per recorded value in the CSV time series (%.12g and a comma).
CSV_BYTES_PER_VALUE = 18


@dataclass(frozen=True)
class Budget:
    """What a run will cost: ``steps`` expected (``bound`` at most), rows and columns recorded."""

    file: str
    key: str  # the key that sets the number of steps (step_s, stop_time_s)
    value: float
    steps: float
    bound: float
    how: str  # how ``steps`` follows from the file
    record_every: int = 1
    columns: int | None = None  # recorded columns, time included (None: not known before the build)

    @property
    def rows(self) -> float:
        return self.steps / self.record_every

    @property
    def record_bytes(self) -> float | None:
        return None if self.columns is None else self.rows * self.columns * CSV_BYTES_PER_VALUE

    def figures(self) -> str:
        record_bytes = self.record_bytes  # None exactly when columns is
        size = f" x {self.columns} columns, about {_bytes(record_bytes)} as CSV" if record_bytes is not None else ""
        return (
            f"expected {_count(self.steps)} steps ({self.how}), at most {_count(self.bound)}; "
            f"record about {_count(self.rows)} rows{size}"
        )


def _count(n: float) -> str:
    return f"{n:,.0f}" if n < 1e9 else f"{n:.3g}" if math.isfinite(n) else "more than can be counted"


def _bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def path_length_m(scenario: Scenario, samples: int = 2001) -> float:
    """Arc length of the desired path (the learned path approaches it; W_0 is the straight line)."""
    pts = scenario.path.geometry().dense(samples)
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def scenario_budget(
    scenario: Scenario,
    file: str,
    step_s: float | None = None,
    step_key: str = "simulation.step_s",
    record_every: int = 1,
    columns: int | None = None,
) -> Budget:
    """Budget of one method's run of ``scenario`` (its iterations) at ``step_s`` (default: the scenario's)."""
    h = scenario.simulation.step_s if step_s is None else step_s
    w, p, n = scenario.waypoints, scenario.planner, scenario.scenario.iterations
    length = max(w.length_m, path_length_m(scenario))
    per_iteration_s = length / p.speed_m_per_s + w.length_m / p.return_speed_m_per_s
    steps = n * per_iteration_s / h
    sim = scenario.simulation.model_copy(update={"step_s": h})
    bound = max_steps(scenario.model_copy(update={"simulation": sim}))
    how = (
        f"iterations = {n}, each about {per_iteration_s:.4g} s: {length:.4g} m at {p.speed_m_per_s:g} m/s and "
        f"{w.length_m:.4g} m back at {p.return_speed_m_per_s:g} m/s, step_s = {h:g} s"
    )
    return Budget(file, step_key, h, steps, bound, how, record_every, columns)


def system_budget(
    spec, scenario: Scenario | None, file: str, iterations: int | None = None, columns: int | None = None
) -> Budget:
    """Budget of a system file's run (``spec``: a validated SystemFile; ``scenario``: its scenario, if any)."""
    meta = spec.system
    if not spec.has_controller or scenario is None:
        steps = meta.stop_time_s / meta.step_s
        return Budget(
            file,
            "system.stop_time_s",
            meta.stop_time_s,
            steps,
            math.ceil(steps),
            f"stop_time_s = {meta.stop_time_s:g} s at step_s = {meta.step_s:g} s",
            meta.record_every_steps,
            columns,
        )
    n = iterations or meta.iterations or scenario.scenario.iterations
    scenario = scenario.model_copy(update={"scenario": scenario.scenario.model_copy(update={"iterations": n})})
    return scenario_budget(scenario, file, meta.step_s, "system.step_s", meta.record_every_steps, columns)


def built_budget(built) -> Budget:
    """Budget of a BuiltSystem (recorded columns known: every output of every component, and time)."""
    columns = 1 + sum(len(c.description.outputs) for c in built.system.components.values())
    return system_budget(built.spec, built.scenario, str(built.file), built.iterations, columns)


def check_budget(budget: Budget, limit: int | None = None, runs: int = 1) -> Budget:
    """``budget`` if its expected steps are within ``limit`` (default DEFAULT_MAX_STEPS); else a ConfigError."""
    limit = DEFAULT_MAX_STEPS if limit is None else limit
    if not budget.steps <= limit:
        each = f" per run ({runs} runs)" if runs > 1 else ""
        override = (
            f"pass --max-steps {math.ceil(budget.steps)} to run it anyway, or change {budget.key}"
            if math.isfinite(budget.steps)
            else f"change {budget.key}"
        )
        raise ConfigError(
            budget.file,
            budget.key,
            budget.value,
            f"the run is too long: {budget.figures()}{each}; the limit is {_count(limit)} steps: {override}",
        )
    return budget
