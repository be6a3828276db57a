"""The simulated Sawyer as it is, apart from the model its controller uses (issue 15).

A plant configuration says how the arm DART simulates differs from the URDF model of the
control law: a wrist payload the law does not know (mass, centre of mass, inertia in the
``right_hand`` frame), joint friction (smooth Coulomb ``tau_c tanh(dq / v_eps)`` plus viscous
``b dq`` per joint), scale errors on the link masses and rotational inertias, a delay of the
torque command in control periods, and white torque noise (seeded). Every value is a flat,
scalar component parameter (``payload_mass_kg``, ``friction_coulomb_right_j3_N_m``, ...), so a
system file or a study sets it like any other parameter. ``plant`` names a preset that fills the
parameters the file does not set: ``ideal`` (plant = model, no friction, delay or noise: the
component as it was before the split) or ``real`` (values and their sources in
``docs/components.md``, section "The robot as it is").

Pure configuration: numpy only, no DART (the DART side is in ``dart_sawyer``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from ..errors import ConfigError

JOINTS = tuple(f"right_j{i}" for i in range(7))
LINKS = tuple(f"right_l{i}" for i in range(7))  # the moving links, child of right_j0..6
AXES = ("x", "y", "z")
INERTIA_KEYS = ("xx", "yy", "zz", "xy", "xz", "yz")
GRAVITY_M_PER_S2 = 9.81
PRESETS = ("ideal", "real")


def _cylinder(mass_kg: float, radius_m: float, length_m: float, centre_z_m: float):
    """(mass, centre of mass, inertia about it) of a solid cylinder along the tool axis z."""
    side = mass_kg * (3 * radius_m**2 + length_m**2) / 12
    return mass_kg, np.array([0.0, 0.0, centre_z_m]), np.diag([side, side, mass_kg * radius_m**2 / 2])


def combine(parts: Sequence[tuple[float, np.ndarray, np.ndarray]]) -> tuple[float, np.ndarray, np.ndarray]:
    """One rigid body from parts (mass, com, inertia about the part's com), same frame:
    total mass, its centre of mass, and the inertia about it (parallel-axis theorem)."""
    mass = sum(m for m, _, _ in parts)
    com = cast(np.ndarray, sum(m * c for m, c, _ in parts) / mass)  # a sum of arrays: parts is not empty
    inertia = np.zeros((3, 3))
    for m, c, i in parts:
        r = c - com
        inertia += i + m * (r @ r * np.eye(3) - np.outer(r, r))
    return mass, com, inertia


#: FT 300 (docs/components.md): 300 g, centre of mass 17 mm along the tool axis (Robotiq FT 300
#: instruction manual, sec. 5.2.1); inertia assumed: a solid cylinder of 75 mm diameter and
#: 37.5 mm height (assumed outer dimensions) about its centre, which is put at the manual's 17 mm.
FT300 = (0.300, np.array([0.0, 0.0, 0.017]), _cylinder(0.300, 0.0375, 0.0375, 0.017)[2])
#: Handle (assumed): 200 g solid cylinder, 30 mm diameter, 100 mm long, on the sensor's far face
#: (37.5 mm, assumed) so its centre is 87.5 mm along the tool axis.
HANDLE = _cylinder(0.200, 0.015, 0.100, 0.0375 + 0.050)
_REAL_PAYLOAD = combine([FT300, HANDLE])


@dataclass(frozen=True)
class Spec:
    unit: str
    low: float
    high: float
    description: str
    integer: bool = False


def _table() -> dict[str, Spec]:
    t: dict[str, Spec] = {
        "payload_mass_kg": Spec("kg", 0.0, 10.0, "unmodelled wrist payload mass (the law does not know it)"),
    }
    for a in AXES:
        t[f"payload_com_{a}_m"] = Spec("m", -0.5, 0.5, f"payload centre of mass {a}, right_hand frame (z: tool axis)")
    for k in INERTIA_KEYS:
        low = 0.0 if k[0] == k[1] else -1.0
        t[f"payload_inertia_{k}_kg_m2"] = Spec(
            "kg.m2", low, 1.0, f"payload inertia {k} about its centre of mass, right_hand axes"
        )
    for j in JOINTS:
        t[f"friction_coulomb_{j}_N_m"] = Spec("N.m", 0.0, 40.0, f"Coulomb friction of {j} (smooth: tanh(dq / v_eps))")
    for j in JOINTS:
        t[f"friction_viscous_{j}_N_m_s_per_rad"] = Spec("N.m.s/rad", 0.0, 100.0, f"viscous friction of {j}")
    t["friction_velocity_scale_rad_per_s"] = Spec("rad/s", 1e-4, 1.0, "v_eps of the smooth Coulomb model")
    for link in LINKS:
        t[f"mass_scale_{link}"] = Spec("1", 0.5, 2.0, f"plant mass of {link} / the model's (COM kept)")
    for link in LINKS:
        t[f"inertia_scale_{link}"] = Spec("1", 0.5, 2.0, f"plant rotational inertia of {link} / the model's")
    t["torque_delay_periods"] = Spec("1", 0, 100, "torque command delay, control periods", integer=True)
    for j in JOINTS:
        t[f"torque_noise_sigma_{j}_N_m"] = Spec("N.m", 0.0, 10.0, f"white torque noise on {j}, standard deviation")
    t["torque_noise_seed"] = Spec("1", 0, 2**32 - 1, "seed of the torque noise", integer=True)
    return t


#: Plant parameters: name -> Spec. Values of the ``ideal`` preset in ``PRESET_VALUES["ideal"]``.
PARAMETERS: dict[str, Spec] = _table()


def _ideal() -> dict[str, float]:
    v = {k: 0.0 for k in PARAMETERS}
    v.update({f"mass_scale_{link}": 1.0 for link in LINKS})
    v.update({f"inertia_scale_{link}": 1.0 for link in LINKS})
    v["friction_velocity_scale_rad_per_s"] = 0.01
    v["torque_delay_periods"] = 0
    v["torque_noise_seed"] = 0
    return v


def _real() -> dict[str, float]:
    """The ``real`` preset; every value's source is in docs/components.md."""
    v = _ideal()
    mass, com, inertia = _REAL_PAYLOAD
    v["payload_mass_kg"] = mass
    v.update({f"payload_com_{a}_m": float(c) for a, c in zip(AXES, com)})
    v.update({f"payload_inertia_{k}_kg_m2": float(inertia[AXES.index(k[0]), AXES.index(k[1])]) for k in INERTIA_KEYS})
    coulomb = (1.0, 1.0, 0.5, 0.5, 0.15, 0.15, 0.15)  # assumed, ~1.2-1.7 % of the effort limits
    viscous = (0.5, 0.5, 0.25, 0.25, 0.05, 0.05, 0.05)  # assumed
    noise = (0.1, 0.1, 0.05, 0.05, 0.02, 0.02, 0.02)  # assumed, 0.1-0.2 % of the effort limits
    for j, c, b, s in zip(JOINTS, coulomb, viscous, noise):
        v[f"friction_coulomb_{j}_N_m"], v[f"friction_viscous_{j}_N_m_s_per_rad"] = c, b
        v[f"torque_noise_sigma_{j}_N_m"] = s
    v["friction_velocity_scale_rad_per_s"] = 0.01  # assumed
    v.update({f"mass_scale_{link}": 1.05 for link in LINKS})  # assumed: +5 % unknown to the law
    v.update({f"inertia_scale_{link}": 1.10 for link in LINKS})  # assumed: +10 %
    v["torque_delay_periods"] = 1  # assumed: one 1 kHz cycle from state read to applied torque
    v["torque_noise_seed"] = 0
    return v


PRESET_VALUES: dict[str, dict[str, float]] = {"ideal": _ideal(), "real": _real()}


def _pair(a: str, b: str) -> str:
    """The INERTIA_KEYS entry of the symmetric pair (a, b): "xy" for ("y", "x")."""
    return a + b if a + b in INERTIA_KEYS else b + a


@dataclass(frozen=True)
class Plant:
    """A resolved plant configuration (arrays per joint / link in ``JOINTS`` / ``LINKS`` order)."""

    payload_mass_kg: float
    payload_com_m: np.ndarray
    payload_inertia_kg_m2: np.ndarray
    coulomb_N_m: np.ndarray
    viscous_N_m_s_per_rad: np.ndarray
    velocity_scale_rad_per_s: float
    mass_scale: np.ndarray
    inertia_scale: np.ndarray
    delay_periods: int
    noise_sigma_N_m: np.ndarray
    noise_seed: int

    @property
    def dynamics_differ(self) -> bool:
        """True when the plant's masses or inertias differ from the law's model."""
        return bool(
            self.payload_mass_kg > 0
            or np.any(self.payload_inertia_kg_m2 != 0)
            or np.any(self.mass_scale != 1.0)
            or np.any(self.inertia_scale != 1.0)
        )

    @property
    def has_friction(self) -> bool:
        return bool(np.any(self.coulomb_N_m > 0) or np.any(self.viscous_N_m_s_per_rad > 0))

    @property
    def has_noise(self) -> bool:
        return bool(np.any(self.noise_sigma_N_m > 0))

    @property
    def ideal(self) -> bool:
        """Plant = model, no friction, delay or noise: the component's original behaviour."""
        return not (self.dynamics_differ or self.has_friction or self.has_noise or self.delay_periods)


def resolve(given: Mapping[str, object], where: str) -> tuple[str, dict, Plant]:
    """(preset name, every plant parameter's value, Plant) from the component parameters.

    ``given`` may hold other (non-plant) parameters; they are ignored here. A plant parameter
    the caller sets overrides the preset's value. Errors name ``where``, the key and the range.
    """
    preset = given.get("plant", "ideal")
    if preset not in PRESETS:
        raise ConfigError(where, "plant", preset, f"must be one of {', '.join(PRESETS)}")
    values = dict(PRESET_VALUES[preset])
    for key, spec in PARAMETERS.items():
        if key not in given:
            continue
        value = given[key]
        if spec.integer:
            if not (isinstance(value, int) and not isinstance(value, bool) and spec.low <= value <= spec.high):
                raise ConfigError(where, key, value, f"must be an integer in [{spec.low}, {spec.high}]")
        else:
            if (
                not isinstance(value, (int, float))
                or isinstance(value, bool)
                or not math.isfinite(value)
                or not spec.low <= value <= spec.high
            ):
                raise ConfigError(where, key, value, f"must be a number in [{spec.low:g}, {spec.high:g}] {spec.unit}")
            value = float(value)
        values[key] = value
    inertia = np.array([[values[f"payload_inertia_{_pair(a, b)}_kg_m2"] for b in AXES] for a in AXES])
    eig = np.linalg.eigvalsh(inertia)
    d = np.diag(inertia)
    if eig.min() < -1e-12 or any(d[i] > d[(i + 1) % 3] + d[(i + 2) % 3] + 1e-12 for i in range(3)):
        raise ConfigError(
            where,
            "payload_inertia_*_kg_m2",
            inertia.round(9).tolist(),
            "must be a physical inertia (positive semi-definite, each diagonal entry <= the sum of the other two)",
        )
    plant = Plant(
        payload_mass_kg=values["payload_mass_kg"],
        payload_com_m=np.array([values[f"payload_com_{a}_m"] for a in AXES]),
        payload_inertia_kg_m2=inertia,
        coulomb_N_m=np.array([values[f"friction_coulomb_{j}_N_m"] for j in JOINTS]),
        viscous_N_m_s_per_rad=np.array([values[f"friction_viscous_{j}_N_m_s_per_rad"] for j in JOINTS]),
        velocity_scale_rad_per_s=values["friction_velocity_scale_rad_per_s"],
        mass_scale=np.array([values[f"mass_scale_{link}"] for link in LINKS]),
        inertia_scale=np.array([values[f"inertia_scale_{link}"] for link in LINKS]),
        delay_periods=int(values["torque_delay_periods"]),
        noise_sigma_N_m=np.array([values[f"torque_noise_sigma_{j}_N_m"] for j in JOINTS]),
        noise_seed=int(values["torque_noise_seed"]),
    )
    return preset, values, plant


class SmoothFriction:
    """Joint friction ``tau_f = -tau_c tanh(dq / v_eps) - b dq``, integrated implicitly and passively.

    The Coulomb term is stiff (slope tau_c / v_eps near dq = 0, far beyond what an explicit
    1 kHz step can take on the light wrist joints), so it is applied as a joint damping whose
    coefficient is the secant of the model at the current velocity ``v``:
    ``d(v) = tau_c tanh(v / v_eps) / v + b`` (``tau_c / v_eps + b`` at v = 0). DART applies joint
    damping at the new velocity ``v'`` (semi-implicit Euler treats it implicitly), so the step
    applies ``-d(v) v'``: exactly the model when the velocity is steady, never of the sign that
    would push the joint along (the friction only dissipates), and stable for any v_eps.
    """

    def __init__(self, coulomb_N_m: np.ndarray, viscous_N_m_s_per_rad: np.ndarray, velocity_scale: float) -> None:
        self.coulomb = np.asarray(coulomb_N_m, float)
        self.viscous = np.asarray(viscous_N_m_s_per_rad, float)
        self.v_eps = float(velocity_scale)
        self._slope = self.coulomb / self.v_eps
        self._ones = np.ones(len(self.coulomb))

    def torque(self, dq: np.ndarray) -> np.ndarray:
        """The friction torque at joint velocity ``dq`` (the model)."""
        return -self.coulomb * np.tanh(dq / self.v_eps) - self.viscous * dq

    def damping(self, dq: np.ndarray) -> np.ndarray:
        """The damping coefficients d(dq) the next step applies at its new velocity (N m s/rad)."""
        x = dq / self.v_eps
        ratio = np.divide(np.tanh(x), x, out=self._ones.copy(), where=np.abs(x) > 1e-12)  # tanh(x)/x, 1 at 0
        return self._slope * ratio + self.viscous
