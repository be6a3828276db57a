"""Python twin of the ``spring_human`` FMU: the spring human of Eq. (4), F_h = K_h (X_h - X).

The FMU's parameters as a dict, on top of ``wpl_mbd.geometry.SinusoidPath`` (which the Python
spring human component uses too): ``target_mode`` 0 ("same_x") is ``same_x_point``, 1 ("nearest")
is ``nearest_point``, the FMU's exact procedure, so the twin matches the FMU to ~1e-12.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from wpl_mbd.errors import ConfigError
from wpl_mbd.geometry import SinusoidPath

#: Parameters of spring_human and their defaults (Table I stiffness, paper-simulation path).
DEFAULTS: dict[str, float] = {
    "stiffness_N_per_m": 10.0,
    "path_amplitude_m": 0.2,
    "path_omega_rad_per_m": 10.0 * math.pi / 3.0,
    "path_phase_rad": 4.0 * math.pi / 3.0,
    "path_offset_m": 0.44,
    "path_x_start_m": -0.7,
    "path_x_end_m": -0.1,
    "plane_z_m": 0.0,
    "target_mode": 0,
}
TARGET_MODES = {"same_x": 0, "nearest": 1}


def _params(params: Mapping[str, object]) -> dict:
    unknown = sorted(set(params) - set(DEFAULTS))
    if unknown:
        raise ConfigError(
            "spring_force params",
            unknown[0],
            params[unknown[0]],
            f"not a spring_human parameter; allowed: {', '.join(DEFAULTS)}",
        )
    p = {**DEFAULTS, **params}
    mode = p["target_mode"]
    p["target_mode"] = TARGET_MODES.get(mode, mode) if isinstance(mode, str) else mode
    if p["target_mode"] not in (0, 1):
        raise ConfigError("spring_force params", "target_mode", mode, "0 / 'same_x' or 1 / 'nearest'")
    return p


def _path(p: dict) -> SinusoidPath:
    return SinusoidPath(
        p["path_amplitude_m"],
        p["path_omega_rad_per_m"],
        p["path_phase_rad"],
        p["path_offset_m"],
        p["path_x_start_m"],
        p["path_x_end_m"],
        p["plane_z_m"],
    )


def target_point(pos_xyz, params: Mapping[str, object] | None = None) -> np.ndarray:
    """X_h (m) for the robot position ``pos_xyz`` (m); ``params`` as ``DEFAULTS`` (missing keys: defaults)."""
    p = _params(params or {})
    path, pos = _path(p), np.array([float(v) for v in pos_xyz])
    return path.nearest_point(pos) if p["target_mode"] == 1 else path.same_x_point(pos)


def spring_force(pos_xyz, params: Mapping[str, object] | None = None) -> np.ndarray:
    """Force (N) the spring human applies at robot position ``pos_xyz`` (m): K_h (X_h - X), Eq. (4)."""
    p = _params(params or {})
    x = np.array([float(v) for v in pos_xyz])
    return p["stiffness_N_per_m"] * (target_point(x, p) - x)
