"""Adam waypoint optimiser: biased moments (Eq. 7-8), bias correction (Eq. 9-10), P* (Eq. 11).

Two readings of the moment bookkeeping (see docs/paper-notes.md, "Adam moments"):

* ``"per_iteration"`` (Algorithm 1 as written): every update in iteration t starts from the
  previous iteration's m_{t-1}, v_{t-1} (lines 6, 19-20, 26); the bias correction uses the
  iteration index t (lines 21-22); at the end of the iteration m_t, v_t become the average of
  all m_t, v_t computed in it (lines 7-8), or the last one (``carry = "last"``).
* ``"per_update"`` (Adam of [16], as used in [17]): the moments run from update to update and
  the bias correction uses the update count k; ``reset_each_iteration`` restarts them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LearningError

EPSILON_PLACEMENTS = ("outside", "inside")
MOMENT_MODES = ("per_iteration", "per_update")
CARRY_MODES = ("mean", "last")


@dataclass(frozen=True)
class AdamParams:
    """Adam hyper-parameters (Table I) and the reading of Algorithm 1 to use."""

    alpha_m: float = 0.01  # updating rate alpha, metres per update
    beta1: float = 0.9
    beta2: float = 0.999
    epsilon: float = 1e-8
    epsilon_placement: str = "outside"  # "outside": Eq. 11; "inside": Algorithm 1 line 23
    moments: str = "per_iteration"
    carry: str = "mean"
    reset_each_iteration: bool = False

    def __post_init__(self) -> None:
        if not self.alpha_m > 0:
            raise LearningError(f"alpha_m = {self.alpha_m!r}: must be > 0")
        for name in ("beta1", "beta2"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise LearningError(f"{name} = {value!r}: must be in [0, 1)")
        if not self.epsilon > 0:
            raise LearningError(f"epsilon = {self.epsilon!r}: must be > 0")
        for name, allowed in (
            ("epsilon_placement", EPSILON_PLACEMENTS),
            ("moments", MOMENT_MODES),
            ("carry", CARRY_MODES),
        ):
            if getattr(self, name) not in allowed:
                raise LearningError(f"{name} = {getattr(self, name)!r}: must be one of {allowed}")


def first_moment(m_prev: np.ndarray, force: np.ndarray, beta1: float) -> np.ndarray:
    """Eq. 7: m_t = beta1 m_{t-1} + (1 - beta1) E F_h (E the unit matrix)."""
    return beta1 * m_prev + (1.0 - beta1) * force


def second_moment(v_prev: np.ndarray, force: np.ndarray, beta2: float) -> np.ndarray:
    """Eq. 8: v_t = beta2 v_{t-1} + (1 - beta2) E F_h^2 (element-wise square)."""
    return beta2 * v_prev + (1.0 - beta2) * force * force


def bias_correct(m: np.ndarray, v: np.ndarray, beta1: float, beta2: float, t: int):
    """Eq. 9-10 (Eq. 10's v_t^-1 read as v_t, as in Algorithm 1 line 22): (m_hat, v_hat)."""
    if t < 1:
        raise LearningError(f"bias correction needs t >= 1, got t = {t}")
    return m / (1.0 - beta1**t), v / (1.0 - beta2**t)


def adam_displacement(
    m_hat: np.ndarray, v_hat: np.ndarray, alpha: float, epsilon: float, placement: str = "outside"
) -> np.ndarray:
    """Eq. 11 per axis: alpha m_hat / (sqrt(v_hat) + eps), or / sqrt(v_hat + eps) (Alg. 1 l. 23)."""
    if placement == "outside":
        return alpha * m_hat / (np.sqrt(v_hat) + epsilon)
    return alpha * m_hat / np.sqrt(v_hat + epsilon)


class AdamWaypointOptimiser:
    """Turns measured interaction forces into waypoint displacements P* - P_end (Eq. 7-11)."""

    def __init__(self, params: AdamParams, dim: int = 3) -> None:
        self.params = params
        self.m = np.zeros(dim)  # m_{t-1} (per_iteration) or the running m (per_update)
        self.v = np.zeros(dim)
        self.iteration = 0
        self.updates = 0  # k: updates since the last reset (per_update)
        self._m_this: list[np.ndarray] = []
        self._v_this: list[np.ndarray] = []

    def begin_iteration(self, t: int) -> None:
        """Start iteration t (1-based, Algorithm 1 line 3)."""
        self.iteration = t
        self._m_this, self._v_this = [], []
        if self.params.moments == "per_update" and self.params.reset_each_iteration:
            self.m, self.v, self.updates = np.zeros_like(self.m), np.zeros_like(self.v), 0

    def step(self, force: np.ndarray) -> np.ndarray:
        """One Adam update from force F_h (N); returns the displacement of P_end (m)."""
        p = self.params
        force = np.asarray(force, dtype=float)
        if p.moments == "per_iteration":
            m_t = first_moment(self.m, force, p.beta1)
            v_t = second_moment(self.v, force, p.beta2)
            self._m_this.append(m_t)
            self._v_this.append(v_t)
            exponent = self.iteration
        else:
            self.m = first_moment(self.m, force, p.beta1)
            self.v = second_moment(self.v, force, p.beta2)
            self.updates += 1
            m_t, v_t, exponent = self.m, self.v, self.updates
        m_hat, v_hat = bias_correct(m_t, v_t, p.beta1, p.beta2, exponent)
        return adam_displacement(m_hat, v_hat, p.alpha_m, p.epsilon, p.epsilon_placement)

    def end_iteration(self) -> None:
        """Algorithm 1 lines 7-8: m_t, v_t <- average (or last) of the m_t, v_t of this iteration."""
        if self.params.moments != "per_iteration" or not self._m_this:
            return
        if self.params.carry == "mean":
            self.m = np.mean(self._m_this, axis=0)
            self.v = np.mean(self._v_this, axis=0)
        else:
            self.m, self.v = self._m_this[-1], self._v_this[-1]
