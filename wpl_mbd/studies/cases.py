"""A study's cases: the product of its factors times its repetitions, each a plain picklable dict.

A case says which system file to build, which swaps to apply, which component parameters
and scenario keys to override, the method and iteration count, and the seeds of its
repetition. ``expand`` validates every key and value against the system before any case runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ConfigError
from .spec import SYSTEM_KEYS, StudyFile, load_study_file, resolve_study

if TYPE_CHECKING:
    from ..components.protocol import ComponentDescription
    from ..config.system_file import SystemFile


@dataclass(frozen=True)
class Factor:
    """One axis of the product: its keys (or ``swap.<component>``) and its points."""

    name: str  # where it comes from in the study file (for errors)
    keys: tuple[str, ...]
    points: list[tuple]
    labels: tuple[str, ...] | None = None


@dataclass
class Study:
    """A validated study: its file, its base system, its cases and their fingerprint."""

    file: Path
    spec: StudyFile
    system_file: Path
    factors: list[Factor]
    cases: list[dict]
    fingerprint: str

    @property
    def name(self) -> str:
        return self.spec.study.name

    @property
    def varied_keys(self) -> list[str]:
        return [k for f in self.factors for k in f.keys]


def _route(key: str, components: set[str], file: str, where: str) -> str:
    """'system', 'scenario' or 'component' for a study key; unknown components are errors."""
    if key in SYSTEM_KEYS:
        return "system"
    head, dot, rest = key.partition(".")
    if head == "study" and rest:
        return "study"
    if head == "system":
        raise ConfigError(file, where, key, f"system keys a study may vary: {list(SYSTEM_KEYS)}")
    if head == "scenario":
        section, dot2, name = rest.partition(".")
        if not (section and dot2 and name):
            raise ConfigError(
                file, where, key, "scenario keys are 'scenario.<section>.<key>', e.g. 'scenario.adam.moments'"
            )
        return "scenario"
    if not (dot and rest):
        raise ConfigError(
            file,
            where,
            key,
            f"must be '<component>.<parameter>', 'scenario.<section>.<key>' or one of {list(SYSTEM_KEYS)}",
        )
    if head not in components:
        raise ConfigError(file, where, key, f"no component '{head}' in the system; components: {sorted(components)}")
    return "component"


def _factors(spec: StudyFile) -> list[Factor]:
    out = []
    for i, v in enumerate(spec.vary):
        out.append(Factor(f"vary[{i}]", v.all_keys, v.points(), v.labels))
    if spec.sample is not None:
        out.append(Factor("sample", tuple(p.key for p in spec.sample.parameters), spec.sample.points()))
    for comp, options in spec.swaps.items():
        out.append(Factor(f"swaps.{comp}", (f"swap.{comp}",), [(name,) for name in options]))
    return out


def repetition_seeds(seed: int, repetition: int, keys: tuple[str, ...]) -> dict[str, int]:
    """The seeds of repetition ``repetition``: numpy SeedSequence(seed, spawn_key=(repetition,)), < 2^31."""
    import numpy as np

    if not keys:
        return {}
    state = np.random.SeedSequence(seed, spawn_key=(repetition,)).generate_state(len(keys))
    return {k: int(s) % (2**31 - 1) for k, s in zip(keys, state)}


def jitter_values(seed: int, repetition: int, jitter: dict[str, str], values: dict) -> dict[str, float]:
    """The jittered values of repetition ``repetition``: value (1 + v u), u ~ U[-1, 1] (SeedSequence(seed, (r, 1)))."""
    import numpy as np

    out = {}
    for i, (key, var) in enumerate(sorted(jitter.items())):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(repetition, 1, i)))
        out[key] = float(values[key]) * (1.0 + float(values[var]) * rng.uniform(-1.0, 1.0))
    return out


def _column_type(key: str, values: list, file: str, where: str) -> str:
    kinds = {type(v) for v in values}
    if kinds <= {bool}:
        return "bool"
    if kinds <= {int}:
        return "int"
    if kinds <= {int, float}:
        return "float"
    if kinds <= {str}:
        return "str"
    raise ConfigError(
        file,
        where,
        key,
        f"the values of one key must be all numbers, all strings or all booleans; "
        f"got {sorted(t.__name__ for t in kinds)}",
    )


#: The most cases a study may expand to unless ``max_cases`` (``--max-cases``) says more: every case is
#: a dict in memory (about BYTES_PER_CASE) before the first one runs, and is listed in run.json.
DEFAULT_MAX_CASES = 100_000
#: The memory of one expanded case (measured on a two-factor study; more keys, more bytes), and its time.
BYTES_PER_CASE = 2_500
SECONDS_PER_CASE = 50e-6


def size_text(spec: StudyFile) -> str:
    """``a x b x ...`` with the factor each number comes from: how the study's case count is made."""
    return " x ".join(f"{n:,} ({name})" for name, n in spec.sizes())


def check_size(spec: StudyFile, file: str, max_cases: int | None = None) -> int:
    """The study's number of cases, computed from its factors before any is expanded; a ConfigError
    (one line with the figures) above ``max_cases`` (default DEFAULT_MAX_CASES)."""
    n = math.prod(k for _, k in spec.sizes())
    limit = DEFAULT_MAX_CASES if max_cases is None else max_cases
    if n > limit:
        given = "the default limit" if max_cases is None else "the limit of --max-cases"
        raise ConfigError(
            file,
            "<cases>",
            None,
            f"{n:,} cases = {size_text(spec)}: more than {limit:,} ({given}); expanding them would take about "
            f"{_size(n * BYTES_PER_CASE)} of memory and {_duration(n * SECONDS_PER_CASE)} before the first case "
            f"runs: give --max-cases {n} to run them all, or fewer values",
        )
    return n


def _size(nbytes: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if nbytes < 1000 or unit == "TB":
            return f"{nbytes:.0f} {unit}" if unit == "B" else f"{nbytes:.1f} {unit}"
        nbytes /= 1000
    raise AssertionError  # the loop returns at "TB"


def _duration(seconds: float) -> str:
    if seconds < 1:
        return "less than a second"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.0f} h"


def expand(path: str | Path, edit=None, max_cases: int | None = None) -> Study:
    """Load, validate and expand a study file into its cases (in a fixed order); more than ``max_cases``
    (default DEFAULT_MAX_CASES) is refused before any is expanded (:func:`check_size`)."""
    from ..config.system_file import load_system_file

    spec, system_file = load_study_file(path, edit)
    file = str(resolve_study(path))
    count = check_size(spec, file, max_cases)
    base, _ = load_system_file(system_file)
    names = set(base.components)
    for reserved in ("scenario", "system", "swap"):
        if reserved in names:
            raise ConfigError(
                str(system_file),
                f"components.{reserved}",
                reserved,
                "a study cannot address a component with this name; rename it",
            )
    factors = _factors(spec)
    seen: dict[str, str] = {}
    for f in factors:
        for k in f.keys:
            if k in seen:
                raise ConfigError(file, f.name, k, f"key is already varied by {seen[k]}")
            seen[k] = f.name
            if not k.startswith("swap."):
                _route(k, names, file, f.name)
        for j, k in enumerate(f.keys):
            _column_type(k, [p[j] for p in f.points], file, f.name)
    for comp in spec.swaps:
        if comp not in names:
            raise ConfigError(
                file, f"swaps.{comp}", comp, f"no component '{comp}' in the system; components: {sorted(names)}"
            )
    for k in spec.repetitions.seed_keys:
        if k in seen:
            raise ConfigError(file, "repetitions.seed_keys", k, f"key is already varied by {seen[k]}")
        if _route(k, names, file, "repetitions.seed_keys") == "system":
            raise ConfigError(file, "repetitions.seed_keys", k, "a seed key is a component parameter or a scenario key")
    for k, var in spec.repetitions.jitter.items():
        if _route(k, names, file, "repetitions.jitter") not in ("component", "scenario"):
            raise ConfigError(
                file, "repetitions.jitter", k, "jitter applies to a component parameter or a scenario key"
            )
        if k not in seen:
            raise ConfigError(file, "repetitions.jitter", k, f"not a varied key; varied: {sorted(seen)}")
        if var not in seen:
            raise ConfigError(file, f"repetitions.jitter.{k}", var, f"not a varied key; varied: {sorted(seen)}")
    for k in (spec.analysis.learning_rate_key, spec.analysis.stiffness_key):
        _route(k, names, file, "analysis")
    if spec.summary.compare is not None and spec.summary.compare not in seen:
        raise ConfigError(file, "summary.compare", spec.summary.compare, f"must be a varied key: {sorted(seen)}")

    cases: list[dict] = []
    combos: list[tuple[dict[str, object], dict[str, str]]] = []
    for combo in itertools.product(*[range(len(f.points)) for f in factors]):
        values: dict[str, object] = {}
        labels: dict[str, str] = {}
        for f, i in zip(factors, combo):
            for k, v in zip(f.keys, f.points[i]):
                values[k] = v
            if f.labels is not None:
                labels["label:" + ",".join(f.keys)] = f.labels[i]
        combos.append((values, labels))
    shared = _shared(spec)  # the same in every case: one object, not one per case
    for r in range(spec.repetitions.count):  # repetition-major: the first cases cover every combination once
        seeds = repetition_seeds(spec.repetitions.seed, r, spec.repetitions.seed_keys)
        for values, labels in combos:
            jittered = jitter_values(spec.repetitions.seed, r, spec.repetitions.jitter, values)
            cases.append(_case(len(cases), r, values, labels, seeds, jittered, spec, system_file, shared))
    assert len(cases) == count  # check_size computes what this expands
    digest = hashlib.sha256(json.dumps([c["content"] for c in cases], sort_keys=True).encode()).hexdigest()[:16]
    study = Study(Path(file), spec, system_file, factors, cases, digest)
    preflight(study)
    return study


def _case(
    index: int,
    repetition: int,
    values: dict,
    labels: dict,
    seeds: dict,
    jittered: dict,
    spec: StudyFile,
    system_file: Path,
    shared: dict,
) -> dict:
    meta = spec.study
    method, iterations = meta.method, meta.iterations
    overrides: dict[str, object] = {}
    scenario_overrides: dict[str, object] = {}
    swaps: dict[str, str] = {}
    for k, v in {**values, **seeds, **jittered}.items():
        if k.startswith("study."):
            continue
        if k.startswith("swap."):
            swaps[k.removeprefix("swap.")] = v
        elif k == "system.method":
            method = v
        elif k == "system.iterations":
            iterations = v
        elif k.startswith("scenario."):
            scenario_overrides[k.removeprefix("scenario.")] = v
        else:
            overrides[k] = v
    swap_specs = {comp: shared["swaps"][comp][opt] for comp, opt in swaps.items()}
    content = {
        "system_file": str(system_file),
        "method": method,
        "iterations": iterations,
        "overrides": overrides,
        "scenario_overrides": scenario_overrides,
        "swaps": swaps,
        "swap_specs": swap_specs,
        "repetition": repetition,
    }
    return {
        "index": index,
        "case_id": f"{index:06d}",
        "repetition": repetition,
        "values": values,
        "labels": labels,
        "seeds": seeds,
        "jittered": {f"{k}@repetition": v for k, v in jittered.items()},
        "content": content,
        "metrics": shared["metrics"],
        "timeseries": meta.timeseries,
        "analysis": shared["analysis"],
    }


def _shared(spec: StudyFile) -> dict:
    """What every case holds the same (read only): the metrics, the analysis, each swap option's dump."""
    return {
        "metrics": list(spec.study.metrics),
        "analysis": spec.analysis.model_dump(mode="json"),
        "swaps": {
            comp: {name: opt.model_dump(mode="json", by_alias=True) for name, opt in options.items()}
            for comp, options in spec.swaps.items()
        },
    }


def preflight(study: Study) -> None:
    """Build (not run) one case of every distinct structure (swaps) and check every scenario variant.

    A key or value the system rejects becomes an error naming the study file and the case now,
    not a failed case later."""
    from ..config.scenario import load_scenario
    from ..config.system_file import load_system_file
    from .case_run import apply_scenario_overrides, build_case, check_shadowing

    file = str(study.file)
    _, scenario_path = load_system_file(study.system_file)
    checked_scenarios: set[str] = set()
    structures: dict[str, dict] = {}
    for case in study.cases:
        c = case["content"]
        so = json.dumps(c["scenario_overrides"], sort_keys=True)
        if so not in checked_scenarios and c["scenario_overrides"]:
            if scenario_path is None:
                raise ConfigError(
                    file,
                    "vary",
                    next(iter(c["scenario_overrides"])),
                    f"the system {study.system_file} has no scenario to change",
                )
            checked_scenarios.add(so)
            try:
                apply_scenario_overrides(load_scenario(scenario_path), c["scenario_overrides"], file)
            except ConfigError as exc:
                raise ConfigError(file, f"case {case['case_id']}: {exc.key}", exc.value, exc.allowed) from None
        structures.setdefault(json.dumps(c["swaps"], sort_keys=True), case)
    for case in structures.values():
        try:
            built = build_case(case["content"], file)
            check_shadowing(built, case["content"], file)
            _release(built)
        except ConfigError as exc:
            what = ", ".join(f"{k} = {v}" for k, v in case["content"]["swaps"].items()) or "the base system"
            where = exc.key if exc.file == file else f"{exc.file}: {exc.key}"
            raise ConfigError(file, f"case {case['case_id']} ({what}): {where}", exc.value, exc.allowed) from None
        except Exception as exc:  # a connection or component error: name the case too
            what = ", ".join(f"{k} = {v}" for k, v in case["content"]["swaps"].items()) or "the base system"
            raise ConfigError(file, f"case {case['case_id']} ({what}): {type(exc).__name__}", None, str(exc)) from None
    _check_ranges(study)


def _check_ranges(study: Study) -> None:
    """Every case's parameter values against the declared ranges of its (swapped) models."""
    from ..assembly.registry import check_parameters, describe
    from ..config.system_file import load_system_file
    from .case_run import apply_swaps

    file = str(study.file)
    base, _ = load_system_file(study.system_file)
    specs: dict[str, SystemFile] = {}
    descriptions: dict[tuple[str, str], ComponentDescription] = {}
    for case in study.cases:
        c = case["content"]
        key = json.dumps(c["swaps"], sort_keys=True)
        if key not in specs:
            specs[key] = apply_swaps(base, c["swap_specs"], file)
        spec = specs[key]
        for ref, value in c["overrides"].items():
            comp, _, param = ref.partition(".")
            cfg = spec.components[comp]
            if (cfg.kind, cfg.model) not in descriptions:
                descriptions[(cfg.kind, cfg.model)] = describe(
                    cfg.kind, cfg.model, str(study.system_file), base=study.system_file.parent
                )
            model = f"FMU '{cfg.model}'" if cfg.kind == "fmu" else f"{cfg.kind} model '{cfg.model}'"
            try:
                check_parameters({param: value}, descriptions[(cfg.kind, cfg.model)], file, comp, model)
            except ConfigError as exc:
                raise ConfigError(file, f"case {case['case_id']}: {exc.key}", exc.value, exc.allowed) from None


def _release(built) -> None:
    for comp in built.system.components.values():
        try:
            comp.terminate()
        except Exception:
            pass


def check_study(path: str | Path, max_cases: int | None = None, max_steps: int | None = None) -> str:
    """``wpl-mbd check STUDY``: expand and pre-build the study (as ``sweep`` does before any case runs),
    check its step budgets; the line saying what it is, with its case count."""
    study = expand(path, max_cases=max_cases)
    check_budgets(study, max_steps)
    structures = len({json.dumps(c["content"]["swaps"], sort_keys=True) for c in study.cases})
    return (
        f"{study.file}: valid study file '{study.name}': {len(study.cases):,} cases = {size_text(study.spec)}; "
        f"{structures} structure(s) built without running, every case within the step budget; "
        f"`wpl-mbd sweep` writes results/studies/{study.name}/"
    )


def check_budgets(study: Study, limit: int | None = None) -> None:
    """Every case's expected steps within ``limit`` (``assembly.budget``, default DEFAULT_MAX_STEPS),
    checked per distinct scenario variant and iteration count before any case runs."""
    from ..assembly.budget import check_budget, system_budget
    from ..config.scenario import load_scenario
    from ..config.system_file import load_system_file
    from .case_run import apply_scenario_overrides

    spec, scenario_path = load_system_file(study.system_file)
    base = load_scenario(scenario_path) if scenario_path is not None else None
    file, checked = str(study.file), set()
    for case in study.cases:
        c = case["content"]
        key = (json.dumps(c["scenario_overrides"], sort_keys=True), c["iterations"])
        if key in checked:
            continue
        checked.add(key)
        scenario = apply_scenario_overrides(base, c["scenario_overrides"], file) if base is not None else None
        try:
            check_budget(system_budget(spec, scenario, str(study.system_file), c["iterations"]), limit)
        except ConfigError as exc:
            raise ConfigError(file, f"case {case['case_id']}: {exc.key}", exc.value, exc.allowed) from None
