"""Record the DART Sawyer's trajectory as the code on main computed it before the plant model
was split from the controller model (issue 15). ``tests/test_robot_plant.py`` checks that the
``ideal`` preset reproduces these numbers (to the bit until the law was compiled, issue 10; now to rounding).

Run once, on the commit named in the output file: ``python tests/data/record_dart_ideal_reference.py``.
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
from pathlib import Path

import numpy as np

from wpl_mbd.components.dart_sawyer import DartSawyer

OUT = Path(__file__).with_name("dart_ideal_reference.json")
H = 0.001


def schedule(k: int) -> dict:
    """Inputs at control step k: moving reference, a human force off for a while, a sensor reading
    80 % of it, and a 10 cm reference jump at k = 250 that saturates the torques."""
    t = k * H
    force = [0.0, 0.0, 0.0] if 40 <= k < 80 else [15 * math.sin(20 * t), -10 + 30 * t, 4 * math.cos(9 * t)]
    x = 0.02 * math.sin(8 * t) + (0.1 if k >= 250 else 0.0)
    return {
        "ref_pos_x_m": x,
        "ref_pos_y_m": 0.5 + 0.01 * t,
        "ref_pos_z_m": 0.0,
        "ref_vel_x_m_per_s": 0.16 * math.cos(8 * t),
        "ref_vel_y_m_per_s": 0.01,
        "ref_acc_x_m_per_s2": -1.28 * math.sin(8 * t),
        "ref_acc_z_m_per_s2": 0.05,
        **{f"ext_force_{a}_N": v for a, v in zip("xyz", force)},
        **{f"meas_force_{a}_N": 0.8 * v for a, v in zip("xyz", force)},
    }


CASES = {
    "tracking": {"mode": "tracking"},
    "compliant": {"mode": "compliant", "stiffness_xy_N_per_m": 500.0, "damping_xy_N_s_per_m": 60.0},
}


def trajectory(parameters: dict) -> dict:
    """200 communication steps of 1 ms, then 20 of 10 ms. Kept: the outputs and the last torque after
    every 10th communication step and the last, and a SHA-256 over the float64 bytes of all of them."""
    r = DartSawyer("robot", **parameters)
    r.initialize(0.0)
    names = DartSawyer.description.output_names
    outputs, torques, digest, k, rows = {}, {}, hashlib.sha256(), 0, []
    steps = [(H, 1)] * 200 + [(10 * H, 10)] * 20
    for i, (h, n) in enumerate(steps):
        r.set_inputs(schedule(k))
        r.do_step(r.t, h)
        k += n
        row = np.array([r.get_outputs()[name] for name in names] + list(r.last_torque), dtype=np.float64)
        digest.update(row.tobytes())
        rows.append([float(v).hex() for v in row])
        if i % 10 == 9 or i == len(steps) - 1:
            outputs[i] = [float(v).hex() for v in row[: len(names)]]
            torques[i] = [float(v).hex() for v in row[len(names) :]]
    return {
        "outputs": outputs,
        "last_torque": torques,
        "sha256": digest.hexdigest(),
        "rows": rows,
        "saturated_steps": r.saturated_steps,
        "max_abs_torque": [float(v).hex() for v in r.max_abs_torque],
    }


if __name__ == "__main__":
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent
    ).stdout.strip()
    data = {
        "commit": commit,
        "output_names": list(DartSawyer.description.output_names),
        "cases": {name: {"parameters": p, **trajectory(p)} for name, p in CASES.items()},
    }
    OUT.write_text(json.dumps(data, indent=0) + "\n")
    print(
        f"wrote {OUT} (commit {commit}); saturated steps:", {k: v["saturated_steps"] for k, v in data["cases"].items()}
    )
