"""Build and run one case of a study; every failure becomes the case's recorded error.

Imported by every worker (process pool or Dask), so it imports the heavy parts lazily.
"""

from __future__ import annotations

import time
import traceback
from pathlib import Path

from ..errors import ConfigError


def apply_swaps(spec, swap_specs: dict[str, dict], file: str):
    """``spec`` (a SystemFile) with the swap options applied (see spec.SwapOption)."""
    from ..config.system_file import ComponentCfg, ConnectionCfg, SystemFile

    components = dict(spec.components)
    connections = list(spec.connections)
    for comp, raw in swap_specs.items():
        where = f"swaps.{comp}"
        base = components[comp]
        if raw["remove"]:
            del components[comp]
            connections = [
                c for c in connections if c.src.partition(".")[0] != comp and c.dst.partition(".")[0] != comp
            ]
        elif raw["kind"] is not None:
            components[comp] = ComponentCfg(kind=raw["kind"], model=raw["model"], parameters=raw["parameters"] or {})
        elif raw["parameters"] is not None:
            components[comp] = base.model_copy(update={"parameters": {**base.parameters, **raw["parameters"]}})
        for text in raw["drop_connections"]:
            src, _, dst = (p.strip() for p in text.partition("->"))
            kept = [c for c in connections if not (c.src == src and c.dst == dst)]
            if len(kept) == len(connections):
                raise ConfigError(
                    file,
                    f"{where}.drop_connections",
                    text,
                    "no such connection in the system file (write it as its 'from -> to')",
                )
            connections = kept
        connections += [ConnectionCfg.model_validate(c) for c in raw["add_connections"]]
    data = spec.model_dump(by_alias=True)
    data["components"] = {k: v.model_dump() for k, v in components.items()}
    data["connections"] = [c.model_dump(by_alias=True) for c in connections]
    return SystemFile.model_validate(data)


def apply_scenario_overrides(scenario, overrides: dict[str, object], file: str):
    """``scenario`` with "section.key" values replaced, validated again (errors name the key)."""
    from ..config.loading import validate

    if not overrides:
        return scenario
    data = scenario.model_dump()
    for ref, value in overrides.items():
        section, _, key = ref.partition(".")
        if section not in data or not isinstance(data[section], dict):
            raise ConfigError(
                file, f"scenario.{ref}", value, f"no scenario section '{section}'; sections: {sorted(data)}"
            )
        if key not in data[section]:
            raise ConfigError(
                file, f"scenario.{ref}", value, f"no key '{key}' in [{section}]; keys: {sorted(data[section])}"
            )
        data[section][key] = value
    try:
        return validate(type(scenario), data, file)
    except ConfigError as exc:
        raise ConfigError(file, f"scenario.{exc.key}", exc.value, exc.allowed) from None


def build_case(content: dict, file: str):
    """The BuiltSystem of a case (swaps, parameter and scenario overrides applied); nothing run."""
    from ..assembly import BuiltSystem, with_parameters
    from ..config.scenario import load_scenario
    from ..config.system_file import load_system_file

    system_file = content["system_file"]
    spec, scenario_path = load_system_file(system_file)
    spec = apply_swaps(spec, content["swap_specs"], file)
    if content["overrides"]:
        spec = with_parameters(spec, content["overrides"], file)
    scenario = None
    if scenario_path is not None:
        scenario = apply_scenario_overrides(load_scenario(scenario_path), content["scenario_overrides"], file)
    return BuiltSystem(spec, Path(system_file), scenario, content["method"], content["iterations"])


#: Scenario sections whose values do not reach a system file's components (they have their own parameters).
SCENARIO_ONLY_SECTIONS = ("human", "robot")


def check_shadowing(built, content: dict, file: str) -> None:
    """A varied scenario key that no component of a system file reads is an error (it would change nothing)."""
    for ref, value in content["scenario_overrides"].items():
        section = ref.partition(".")[0]
        if section in SCENARIO_ONLY_SECTIONS:
            raise ConfigError(
                file,
                f"scenario.{ref}",
                value,
                f"has no effect: a system file's components take their parameters from the system "
                f"file, not from the scenario's [{section}]; vary '{section}.<parameter>' instead",
            )


def _description(cfg, system_file: str):
    """The registry's description of the model in ``cfg`` (parameters with their start values)."""
    from ..assembly.registry import describe

    return describe(cfg.kind, cfg.model, system_file, base=Path(system_file).parent)


def _lookup(built, key: str):
    """The value a case ran with for ``key`` (scenario key or component parameter), or None."""
    if key.startswith("scenario."):
        obj = built.scenario
        for part in key.split(".")[1:]:
            obj = getattr(obj, part, None) if obj is not None else None
        return obj
    comp, _, param = key.partition(".")
    cfg = built.spec.components.get(comp)
    if cfg is None:
        return None
    value = cfg.parameters.get(param)
    if value is None:  # the model's declared default
        value = next((p.start for p in _description(cfg, str(built.file)).parameters if p.name == param), None)
    return value


def _declared_start(cfg, name: str, system_file: str):
    """The declared default of parameter ``name`` of the model in ``cfg``, else None."""
    return next((p.start for p in _description(cfg, system_file).parameters if p.name == name), None)


def loop_stiffness(content: dict, file: str, human_stiffness: float) -> float | None:
    """Force per metre of waypoint error the ILC sees, quasi-statically: the arm K_h, the hand
    contact K_c (msd humans) and, for a compliant DART robot with K_p > 0, its K_p in x-y, in
    series: F = K (y_d - r) with 1/K = 1/K_h + 1/K_c + 1/K_p (Eq. 13 with K for K_h); the chain of
    wpl_mbd.analysis.from_system_file, here per case without building the system. None without a human."""
    from ..assembly import with_parameters
    from ..config.system_file import load_system_file

    spec, _ = load_system_file(content["system_file"])
    spec = apply_swaps(spec, content["swap_specs"], file)
    if content["overrides"]:
        spec = with_parameters(spec, content["overrides"], file)
    human, robot = spec.components.get("human"), spec.components.get("robot")
    if human is None:
        return None
    springs = [human_stiffness]
    system_file = content["system_file"]
    kc = human.parameters.get(
        "contact_stiffness_N_per_m", _declared_start(human, "contact_stiffness_N_per_m", system_file)
    )
    if kc is not None:
        springs.append(float(kc))
    if robot is not None and robot.kind == "dart":
        mode = robot.parameters.get("mode", _declared_start(robot, "mode", system_file))
        if mode == "compliant":
            kp = robot.parameters.get(
                "stiffness_xy_N_per_m", _declared_start(robot, "stiffness_xy_N_per_m", system_file)
            )
            if float(kp) > 0:  # K_p = 0: damping only, no spring in the chain
                springs.append(float(kp))
    return 1.0 / sum(1.0 / k for k in springs) if all(k > 0 for k in springs) else 0.0


def analysis_prediction(built, analysis: dict) -> dict:
    """lambda, K_h and rho = |1 - lambda K_h| (Eq. 15) of the case's ILC; None without an ILC."""
    from ..learning.ilc import ilc_contraction

    out: dict[str, float | None] = {
        "analysis_lambda_m_per_N": None,
        "analysis_stiffness_N_per_m": None,
        "analysis_rho": None,
    }
    if built.scenario is None or built.method not in ("proposed", "ilc"):
        return out
    key = analysis["learning_rate_key"]
    if built.method == "ilc" and key == "scenario.ilc.learning_rate_m_per_N":
        key = "scenario.spatial_ilc.learning_rate_m_per_N"  # the spatial ILC baseline has its own gain
    lam, k = _lookup(built, key), _lookup(built, analysis["stiffness_key"])
    if isinstance(lam, (int, float)) and isinstance(k, (int, float)):
        out.update(
            analysis_lambda_m_per_N=float(lam),
            analysis_stiffness_N_per_m=float(k),
            analysis_rho=float(ilc_contraction(float(lam), float(k))),
        )
    return out


def run_case(case: dict, file: str = "<study>") -> dict:
    """Run one case; returns its result (never raises: an error is recorded with its message)."""
    from ..evaluation.metrics import iterations_to_converge
    from ..report.metrics import method_metrics

    t0 = time.perf_counter()
    result = {
        "case_id": case["case_id"],
        "error": None,
        "iterations": [],
        "steps": None,
        "converged_at_force_function_zero": None,
        "converged_at_mean_path_error": None,
        "analysis_lambda_m_per_N": None,
        "analysis_stiffness_N_per_m": None,
        "analysis_rho": None,
        "path_error_tolerance_m": None,
        "method": case["content"]["method"],
        "timeseries": None,
    }
    try:
        built = build_case(case["content"], file)
        result["method"] = built.method
        result.update(analysis_prediction(built, case["analysis"]))
        run = built.run()
        result["steps"] = run.steps
        if built.controller is None:
            raise ConfigError(
                file,
                "study.system",
                case["content"]["system_file"],
                "a study needs a system with a controller (it keeps per-iteration metrics)",
            )
        metrics = method_metrics(built.scenario, run)
        rows = metrics["iterations"]
        tol = built.scenario.convergence.path_error_tolerance_m
        result["path_error_tolerance_m"] = tol
        result["converged_at_force_function_zero"] = iterations_to_converge(rows, "force_function_zero", tol)
        result["converged_at_mean_path_error"] = iterations_to_converge(rows, "mean_path_error", tol)
        result["iterations"] = [{"iteration": r["iteration"], **{m: r[m] for m in case["metrics"]}} for r in rows]
        result["error"] = run.error
        if case["timeseries"]:
            rec = run.recorder
            arr = rec.as_array()
            result["timeseries"] = {c: arr[:, i].tolist() for i, c in enumerate(rec.columns)}
    except Exception as exc:  # recorded with the case; the study goes on
        result["error"] = f"{type(exc).__name__}: {exc}"
        result["traceback"] = traceback.format_exc(limit=8)
    result["wall_s"] = time.perf_counter() - t0
    return result
