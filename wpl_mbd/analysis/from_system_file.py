"""The analysis inputs of a system file: read from its components, with where each came from.

* human: the human slot's parameters (an msd human FMU: hand mass, arm stiffness and damping,
  contact stiffness and damping; a spring human: its stiffness, no mass, no damping), the FMU's
  declared start values where the file sets none;
* sensor: the ft_sensor FMU's sample rate, delay and noise;
* robot: the DART Sawyer's mode and x-y gains K_p, K_v, and H_e from its operational-space mass
  Lambda(q) = (J_v M^-1 J_v^T)^-1 along the desired path (IK of the path points, hand pointing
  down, the posture pulled towards the start pose): the eigenvalues of its x-y block (z is held
  by the stiff z gains), their range, and the worst case (the H_e with the smallest delay margin
  of the robot impedance force);
* the ILC's K_h: the static force per unit waypoint error through the chain the controller sees
  (robot K_p in compliant mode, arm spring, contact spring in series; Eq. 12's K_h when the robot
  is ideal and the human a spring).

A system file's ``[analysis]`` table overrides any of :data:`OVERRIDES`; values the system does
not determine (stiffness interval, the headline mode with an ideal robot) come from the scenario's
``[analysis]`` block. :func:`system_analysis_params` returns the parameters and a provenance
dict: parameter -> "where it came from".
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from . import margins as mg
from .from_scenario import analysis_params
from .report import AnalysisParams

#: keys of a system file's [analysis] table and the AnalysisParams field each sets
OVERRIDES = {
    "robot_mass_kg": "robot_mass_kg",
    "robot_stiffness_N_per_m": "robot_stiffness_N_per_m",
    "robot_damping_N_s_per_m": "robot_damping_Ns_per_m",
    "human_mass_kg": "human_mass_kg",
    "human_damping_N_s_per_m": "human_damping_Ns_per_m",
    "human_stiffness_N_per_m": "human_stiffness_N_per_m",
    "contact_stiffness_N_per_m": "human_contact_stiffness_N_per_m",
    "contact_damping_N_s_per_m": "human_contact_damping_Ns_per_m",
    "sensor_rate_Hz": "sensor_rate_Hz",
    "sensor_delay_s": "sensor_delay_s",
    "sensor_sigma_N": "sensor_sigma_N",
    "mode": "mode",
    "stiffness_interval_N_per_m": "K_h_interval",
    "ilc_stiffness_N_per_m": "K_h",
}

MSD_MODELS = ("msd_human", "msd_human_delayed")


def _component_params(comp) -> dict:
    """Effective parameters: declared start values, then what the file set."""
    out = {p.name: p.start for p in comp.description.parameters}
    vals = comp.parameters() if callable(getattr(comp, "parameters", None)) else getattr(comp, "parameters", {})
    out.update(vals or {})
    return out


def task_mass_along_path(robot, scenario, n_points: int = 15) -> dict:
    """Eigenvalues of the x-y block of the DART Sawyer's Lambda(q) at ``n_points`` desired-path points."""
    model = robot.model
    path = scenario.path.geometry()
    xs = np.linspace(path.x_start_m, path.x_end_m, n_points)
    q = robot.q_start
    lo, hi, yy = [], [], []
    for x in xs:
        target = np.array([x, float(path.y(np.array([x]))[0]), scenario.path.plane_z_m]) + robot.origin
        q = model.solve_ik(target, q_seed=q, q_posture=robot.q_start, margin_rad=0.05)
        lam = model.task_mass_matrix(q)
        e = np.linalg.eigvalsh(lam[:2, :2])
        lo.append(float(e[0]))
        hi.append(float(e[1]))
        yy.append(float(lam[1, 1]))
    return {"x_m": xs, "eig_min_kg": np.array(lo), "eig_max_kg": np.array(hi), "Lambda_yy_kg": np.array(yy)}


def check_overrides(table: dict, file: str) -> dict:
    """The [analysis] table of a system file, checked: key -> value (floats; mode a string)."""
    out = {}
    for key, value in table.items():
        if key not in OVERRIDES:
            raise ConfigError(file, f"analysis.{key}", value, f"unknown key; allowed: {sorted(OVERRIDES)}")
        if key == "mode":
            if value not in mg.MODES:
                raise ConfigError(file, "analysis.mode", value, f"one of {mg.MODES}")
        elif key == "stiffness_interval_N_per_m":
            if not (isinstance(value, list) and len(value) == 2 and 0 < value[0] <= value[1]):
                raise ConfigError(file, f"analysis.{key}", value, "[lo, hi] with 0 < lo <= hi (N/m)")
            value = tuple(float(v) for v in value)
        elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(file, f"analysis.{key}", value, "a finite number >= 0")
        else:
            value = float(value)
        out[key] = value
    return out


def system_analysis_params(path: str | Path) -> tuple[AnalysisParams, dict, dict]:
    """(params, provenance, extra) of the system file at ``path`` (see the module docstring)."""
    from ..assembly import load_system
    from ..components.dart_sawyer import DartSawyer
    from ..components.spring_human import SpringHuman
    from ..config.system_file import load_system_file

    path = Path(path)
    spec0, _ = load_system_file(path)
    overrides = check_overrides(spec0.analysis, str(path))
    built = load_system(path)
    if built.scenario is None:
        raise ConfigError(str(path), "system.scenario", None, "required by analyze (lambda, f_tau, the path)")
    spec, scenario = built.spec, built.scenario
    base = analysis_params(scenario)
    fields: dict = {}
    src: dict = {}
    extra: dict = {"system_file": str(path)}
    comps = built.system.components
    for name in ("lambda_", "f_tau", "initial_error_m"):
        src[name] = f"scenario {scenario.scenario.name}"
    # ---- human -------------------------------------------------------------------------------
    human = comps.get("human")
    cfg = spec.components.get("human")
    where = f"{path.name} components.human"
    if human is None:
        raise ConfigError(str(path), "components.human", None, "a human slot (the analysis models its impedance)")
    assert cfg is not None  # the system was built from this spec: its human slot is there
    if cfg.kind == "fmu" and Path(cfg.model).stem in MSD_MODELS:
        hp = _component_params(human)
        set_keys = set(cfg.parameters)
        for key, field in (
            ("hand_mass_kg", "human_mass_kg"),
            ("damping_N_s_per_m", "human_damping_Ns_per_m"),
            ("stiffness_N_per_m", "human_stiffness_N_per_m"),
            ("contact_stiffness_N_per_m", "human_contact_stiffness_N_per_m"),
            ("contact_damping_N_s_per_m", "human_contact_damping_Ns_per_m"),
        ):
            fields[field] = float(hp[key])
            src[field] = f"{where}.parameters.{key}" + ("" if key in set_keys else f" (FMU {cfg.model} start value)")
        extra["human_model"] = f"{cfg.model} (hand mass on arm spring-damper, contact spring-damper)"
        extra["reaction_delay_s"] = float(hp.get("reaction_delay_s", 0.0))
    elif isinstance(human, SpringHuman) or (cfg.kind == "fmu" and Path(cfg.model).stem == "spring_human"):
        k = float(human.k if isinstance(human, SpringHuman) else _component_params(human)["stiffness_N_per_m"])
        fields.update(human_mass_kg=0.0, human_damping_Ns_per_m=0.0, human_stiffness_N_per_m=k)
        for f in ("human_mass_kg", "human_damping_Ns_per_m"):
            src[f] = f"{where} ({cfg.model}: a spring, Eq. 4)"
        src["human_stiffness_N_per_m"] = f"{where}.parameters.stiffness_N_per_m"
        extra["human_model"] = f"{cfg.model} (spring, Eq. 4)"
    else:
        raise ConfigError(
            str(path),
            "components.human.model",
            cfg.model,
            "a human the analysis models: msd_human, msd_human_delayed, spring_human",
        )
    # ---- sensor ------------------------------------------------------------------------------
    sensor = comps.get("sensor")
    if sensor is not None and spec.components["sensor"].kind == "fmu":
        sp = _component_params(sensor)
        for key, field in (
            ("sample_rate_Hz", "sensor_rate_Hz"),
            ("delay_s", "sensor_delay_s"),
            ("noise_sigma_N", "sensor_sigma_N"),
        ):
            fields[field] = float(sp[key])
            src[field] = f"{path.name} components.sensor.parameters.{key}"
    else:
        for field in ("sensor_rate_Hz", "sensor_delay_s", "sensor_sigma_N"):
            src[field] = f"scenario [analysis] (no sensor FMU in {path.name})"
    # ---- robot -------------------------------------------------------------------------------
    robot = comps.get("robot")
    if isinstance(robot, DartSawyer):
        rp = robot.parameters
        kp, kv = float(rp["stiffness_xy_N_per_m"]), float(rp["damping_xy_N_s_per_m"])
        fields["mode"] = rp["mode"]
        fields["control_period_s"] = float(rp["control_period_s"])
        src["mode"] = f"{path.name} components.robot.parameters.mode"
        for key in ("stiffness_xy_N_per_m", "damping_xy_N_s_per_m"):
            src[f"robot.{key}"] = f"{path.name} components.robot.parameters.{key}" + (
                "" if key in spec.components["robot"].parameters else " (DART Sawyer default)"
            )
        lam = task_mass_along_path(robot, scenario)
        extra["task_mass"] = lam
        lo, hi = float(np.min(lam["eig_min_kg"])), float(np.max(lam["eig_max_kg"]))
        fields["robot_mass_range_kg"] = (lo, hi)
        fields["robot_gains"] = (kp, kv)
        src["robot_mass_kg"] = (
            f"DART Sawyer Lambda along the desired path: eigenvalues of its x-y block in "
            f"[{lo:.3g}, {hi:.3g}] kg; worst case taken"
        )
    else:
        src["robot_mass_kg"] = "scenario [analysis] robot_mass_kg (ideal robot: no Lambda)"
    # ---- overrides (checked before any component was built) ---------------------------------
    for key, value in overrides.items():
        field = OVERRIDES[key]
        if key == "robot_mass_kg":
            fields.pop("robot_mass_range_kg", None)
        if key in ("robot_stiffness_N_per_m", "robot_damping_N_s_per_m") and "robot_gains" in fields:
            kp, kv = fields["robot_gains"]
            fields["robot_gains"] = (value, kv) if key == "robot_stiffness_N_per_m" else (kp, value)
            src[f"robot.{'stiffness' if 'stiff' in key else 'damping'}_xy_N_per_m"] = f"{path.name} [analysis] {key}"
            continue
        fields[field] = value
        src[field] = f"{path.name} [analysis] {key} (override)"
    params = _assemble(base, fields, src)
    for key in ("K_h_interval",):
        src.setdefault(key, f"scenario {scenario.scenario.name} [analysis]")
    params = params.with_provenance(src)
    extra["scenario"] = scenario
    extra["built"] = built
    return params, src, extra


def _assemble(base: AnalysisParams, f: dict, src: dict) -> AnalysisParams:
    import dataclasses

    kw = {}
    for name in (
        "human_mass_kg",
        "human_damping_Ns_per_m",
        "human_contact_stiffness_N_per_m",
        "human_contact_damping_Ns_per_m",
        "sensor_rate_Hz",
        "sensor_delay_s",
        "sensor_sigma_N",
        "mode",
        "control_period_s",
        "K_h_interval",
    ):
        if name in f:
            kw[name] = f[name]
    k_arm = f.get("human_stiffness_N_per_m", float(base.K_h))
    kw["human_stiffness_N_per_m"] = k_arm
    src.setdefault("human_stiffness_N_per_m", "scenario human.stiffness_N_per_m")
    if "robot_gains" in f:
        kp, kv = f["robot_gains"]
        masses = f.get("robot_mass_range_kg")
        H = f.get("robot_mass_kg", masses[0] if masses else base.compliant.mass_kg)
        kw["compliant"] = mg.RobotImpedance(H, kp, kv)
        kw["tracking"] = mg.RobotImpedance(H, kp, kv)
        kw["robot_mass_range_kg"] = masses
    elif "robot_mass_kg" in f:
        kw["compliant"] = dataclasses.replace(base.compliant, mass_kg=f["robot_mass_kg"])
        kw["tracking"] = dataclasses.replace(base.tracking, mass_kg=f["robot_mass_kg"])
    # the ILC's K_h: the force per unit waypoint error through the series chain (see the docstring)
    if "K_h" in f:
        kw["K_h"] = f["K_h"]
    else:
        chain = [("arm stiffness", k_arm)]
        kc = f.get("human_contact_stiffness_N_per_m", math.inf)
        if math.isfinite(kc):
            chain.append(("contact stiffness", kc))
        mode = f.get("mode", base.mode)
        if "robot_gains" in f and mode == "compliant" and f["robot_gains"][0] > 0:
            chain.append(("robot K_p (compliant)", f["robot_gains"][0]))
        kw["K_h"] = 1.0 / sum(1.0 / k for _, k in chain)
        src["K_h"] = (
            " in series with ".join(f"{n} {k:g}" for n, k in chain)
            + f" = {kw['K_h']:.4g} N/m (static force per unit waypoint error)"
        )
        if "K_h_interval" not in f and base.K_h_interval is not None:  # the scenario's arm interval, mapped
            rest = sum(1.0 / k for _, k in chain[1:])
            kw["K_h_interval"] = tuple(1.0 / (1.0 / k + rest) for k in base.K_h_interval)
            src["K_h_interval"] = (
                f"scenario [analysis] stiffness_interval_N_per_m {list(base.K_h_interval)} "
                f"(arm), through the same series chain: [{kw['K_h_interval'][0]:.4g}, "
                f"{kw['K_h_interval'][1]:.4g}] N/m"
            )
    return dataclasses.replace(base, **kw)
