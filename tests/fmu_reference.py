"""Fixed runs of the four original FMUs whose outputs are stored bit for bit in
``tests/data/fmu_reference.npz`` (recorded from the hand-written FMUs before their variables were
generated from ``variables.toml``; ``python tests/fmu_reference.py record`` writes it again)."""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

import numpy as np

DATA = Path(__file__).parent / "data" / "fmu_reference.npz"
STEPS, H = 1500, 1e-3


def _robot(t):
    """A robot moving along x through the path with a lateral wobble, and its velocity."""
    x, vx = -0.75 + 0.5 * t, 0.5
    y, vy = 0.4 + 0.05 * math.sin(7.0 * t), 0.35 * math.cos(7.0 * t)
    z, vz = 0.01 * math.cos(3.0 * t), -0.03 * math.sin(3.0 * t)
    return {"pos_x_m": x, "pos_y_m": y, "pos_z_m": z, "vel_x_m_per_s": vx, "vel_y_m_per_s": vy, "vel_z_m_per_s": vz}


def _human(t, with_vel=True):
    u = _robot(t)
    if not with_vel:
        u = {k: v for k, v in u.items() if k.startswith("pos")}
    return u


def _msd(t):
    u = _human(t)
    u.update(iteration=0.0 if t < 0.6 else 1.0, learning=0.0 if 1.2 <= t < 1.3 else 1.0)
    return u


def _force(t):
    return {"force_x_N": 20.0 * math.sin(11.0 * t), "force_y_N": -7.5 + 3.0 * t, "force_z_N": 250.0 * t}


#: name -> (FMU, parameters, inputs(t))
CASES = {
    "spring_same_x": ("spring_human", {"stiffness_N_per_m": 25.0}, lambda t: _human(t, False)),
    "spring_nearest": ("spring_human", {"target_mode": 1}, lambda t: _human(t, False)),
    "msd_time": ("msd_human", {"period_s": 0.8, "period_spread": 0.2, "seed": 3}, _msd),
    "msd_follow": ("msd_human", {"progression_mode": 1}, _msd),
    "delayed_time": ("msd_human_delayed", {"period_s": 0.8, "seed": 3}, _msd),
    "delayed_follow": ("msd_human_delayed", {"progression_mode": 1, "reaction_delay_s": 0.05}, _msd),
    "sensor_default": ("ft_sensor", {"seed": 7}, _force),
    "sensor_biased": (
        "ft_sensor",
        {"noise_sigma_N": 0.0, "bias_y_N": 0.25, "drift_N_per_s": 0.5, "delay_s": 0.0234, "sample_rate_Hz": 333.0},
        _force,
    ),
}


def run_case(fmu_path: str, params: dict, inputs_at) -> np.ndarray:
    """Every Real output and local at t = 5 i H, i = 0..STEPS/5 (inputs set first), in declaration order."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(fmu_path)
    var = {v.name: v for v in md.modelVariables}
    observed = [v.valueReference for v in md.modelVariables if v.type == "Real" and v.causality in ("output", "local")]
    unzip = extract(fmu_path)
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="reference"
    )
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        for name, value in params.items():
            v = var[name]
            if v.type == "Real":
                fmu.setReal([v.valueReference], [float(value)])
            else:
                fmu.setInteger([v.valueReference], [int(value)])

        def set_inputs(t):
            u = {k: x for k, x in inputs_at(t).items() if k in var}
            fmu.setReal([var[k].valueReference for k in u], list(u.values()))

        set_inputs(0.0)
        fmu.exitInitializationMode()
        rows = []
        for i in range(STEPS + 1):
            t = i * H
            set_inputs(t)
            rows.append(fmu.getReal(observed))
            if i < STEPS:
                fmu.doStep(t, H)
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return np.array(rows[::5], dtype=np.float64)


def run_all(fmus: dict) -> dict[str, np.ndarray]:
    return {case: run_case(str(fmus[model]), params, inputs) for case, (model, params, inputs) in CASES.items()}


if __name__ == "__main__" and sys.argv[1:] == ["record"]:
    from wpl_mbd.fmu_build import build_fmus

    DATA.parent.mkdir(exist_ok=True)
    runs = run_all(build_fmus(sorted({m for m, _, _ in CASES.values()}), force=True))
    np.savez_compressed(DATA, **runs)
    print({k: v.shape for k, v in runs.items()})
