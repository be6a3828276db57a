"""Model-based analysis report: ILC convergence, robustness, dead zone, noise floor, margins.

Entry points for the CLI (``wpl-mbd analyze models/<scenario>.toml``):

* :func:`check_convergence` ``(lambda_, K_h) -> (converges, rho, message)``: a quick pre-flight
  check before a simulation starts.
* :func:`analyze` ``(params, out_dir) -> dict``: writes ``report.md``, PNG figures and
  ``analysis.json`` into ``out_dir`` and returns the same content as a dict (with ``math.inf``
  where the JSON file has the string ``"inf"``).

JSON conventions (:func:`to_jsonable`): ``math.inf`` / ``-math.inf`` -> the strings ``"inf"`` /
``"-inf"`` (``float("inf")`` parses them back), NaN -> ``null``, numpy arrays -> nested lists,
complex numbers -> ``[re, im]``.

Defaults of :class:`AnalysisParams`: the paper's Table I for lambda = 0.015, K_h = 10 N/m and
f_tau = 1 N. Everything else is an engineering value, not from the paper (listed in
``report.md``): F/T sensor noise 0.1 N per axis (order of magnitude of a Robotiq FT300's
signal noise), 100 Hz output rate, 10 ms transport delay (ROS), Pade order 5; robot effective
endpoint mass 4 kg; compliant mode K_p = 0 N/m, K_v = 20 N s/m (the paper's Sec. V impedance
baseline sets the X/Y stiffness to 0); tracking mode K_p = 1000 N/m, K_v = 90 N s/m (damping
ratio ~0.7); human arm endpoint mass 1.5 kg, damping 15 N s/m, stiffness = K_h; initial waypoint
error 0.2 m (the amplitude of the paper's Sec. IV sinusoidal path).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from . import convergence as cv
from . import delays as dl
from . import ilc_symbolic as sym
from . import lmi, render
from . import margins as mg
from . import proof as pf
from . import sampled_data as sd

_WHERE = "<AnalysisParams>"

#: what :func:`analyze` reports to its ``stage`` callback, in this order
STAGES = (
    "ILC convergence (Eq. 13-17), robust range, dead zone, noise floor",
    "interaction-loop margins (python-control)",
    "delay margins at each loop location",
    "sampled-data margins",
    "proof (LMI)",
    "figures, analysis.json, report.md",
)

__all__ = ["AnalysisParams", "analyze", "check_convergence", "to_jsonable"]


def _tuplify(x):
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return float(a)
    if a.ndim == 1:
        return tuple(float(v) for v in a)
    return tuple(tuple(float(v) for v in row) for row in a)


@dataclass(frozen=True)
class AnalysisParams:
    """Inputs of :func:`analyze` (SI units). Matrices are stored as nested tuples.

    ``lambda_``: ILC learning rate, scalar (paper) or per-axis vector / full matrix Lambda.
    ``K_h``: human stiffness, scalar (paper) or SPD matrix (N/m).
    ``K_h_interval``: optional (k_lo, k_hi) for a scalar K_h known only within bounds.
    ``K_h_set``: optional :class:`~wpl_mbd.analysis.convergence.StiffnessSet` of SPD matrices.
    ``f_tau``: force threshold (N) and ``dead_zone_threshold`` "norm" (paper) or "per_axis".
    ``sensor_sigma_N``: force noise std per axis; ``samples_per_waypoint``: samples averaged.
    ``sensor_rate_Hz``, ``sensor_delay_s``, ``pade_order``, ``sensor_cutoff_Hz``: F/T sensor.
    ``mode``: the interaction mode whose margins are the top-level ``gain_margin_dB`` etc.
    ``compliant`` / ``tracking``: robot impedance (H_e, K_p, K_v) per mode.
    ``human_*``: arm endpoint mass / damping; ``human_stiffness_N_per_m`` None means use K_h
    (its eigenvalues for a matrix).
    ``stiff_arm_N_per_m``: second human stiffness used in the delay sweep (co-contracted arm).
    """

    lambda_: Any = 0.015
    K_h: Any = 10.0
    K_h_interval: tuple | None = None
    K_h_set: cv.StiffnessSet | None = None
    f_tau: float = 1.0
    dead_zone_threshold: str = "norm"
    sensor_sigma_N: float = 0.1
    samples_per_waypoint: int = 1
    sensor_rate_Hz: float = 100.0
    sensor_delay_s: float = 0.010
    pade_order: int = 5
    sensor_cutoff_Hz: float | None = None
    mode: str = "tracking"
    compliant: mg.RobotImpedance = mg.RobotImpedance(mass_kg=4.0, stiffness_N_per_m=0.0, damping_Ns_per_m=20.0)
    tracking: mg.RobotImpedance = mg.RobotImpedance(mass_kg=4.0, stiffness_N_per_m=1000.0, damping_Ns_per_m=90.0)
    human_mass_kg: float = 1.5
    human_damping_Ns_per_m: float = 15.0
    human_stiffness_N_per_m: float | None = None
    human_contact_stiffness_N_per_m: float = math.inf
    human_contact_damping_Ns_per_m: float = math.inf
    control_period_s: float = 0.001
    robot_mass_range_kg: tuple | None = None
    provenance: tuple = ()
    adam_alpha_m: float | None = None
    adam_beta1: float = 0.9
    adam_beta2: float = 0.999
    max_replans_per_segment: int = 100
    waypoint_count: int | None = None
    waypoint_spacing_m: float | None = None
    planner_speed_m_per_s: float | None = None
    compliant_uses_measured_force: bool = False
    stiff_arm_N_per_m: float = 5000.0
    error_ratio: float = 0.05
    initial_error_m: float = 0.2
    n_iterations: int = 60
    seed: int = 0

    def __post_init__(self) -> None:
        lam = np.asarray(self.lambda_, dtype=float)
        K = np.asarray(self.K_h, dtype=float)
        if lam.ndim > 2 or K.ndim > 2 or (K.ndim == 2 and K.shape[0] != K.shape[1]) or K.ndim == 1:
            raise ConfigError(_WHERE, "K_h", self.K_h, "a scalar or a square SPD matrix (N/m)")
        if K.ndim == 2:
            if not np.allclose(K, K.T) or np.min(np.linalg.eigvalsh(0.5 * (K + K.T))) <= 0:
                raise ConfigError(_WHERE, "K_h", K.tolist(), "a symmetric positive definite matrix (N/m)")
        elif not (math.isfinite(float(K)) and float(K) > 0):
            raise ConfigError(_WHERE, "K_h", self.K_h, "> 0 N/m")
        n = K.shape[0] if K.ndim == 2 else None
        if lam.ndim == 0:
            if not (math.isfinite(float(lam)) and float(lam) > 0):
                raise ConfigError(_WHERE, "lambda", self.lambda_, "> 0")
        else:
            m = lam.shape[0]
            if (
                (lam.ndim == 2 and lam.shape[0] != lam.shape[1])
                or (n is not None and m != n)
                or not np.all(np.isfinite(lam))
            ):
                raise ConfigError(
                    _WHERE, "lambda", self.lambda_, "a scalar, a per-axis vector or a square matrix matching K_h"
                )
        object.__setattr__(self, "lambda_", _tuplify(lam))
        object.__setattr__(self, "K_h", _tuplify(K))
        if self.K_h_interval is not None:
            iv = cv.KhInterval(*self.K_h_interval)
            object.__setattr__(self, "K_h_interval", (iv.k_lo, iv.k_hi))
        if self.K_h_set is not None and not isinstance(self.K_h_set, cv.StiffnessSet):
            raise ConfigError(_WHERE, "K_h_set", self.K_h_set, "a StiffnessSet")
        for name in ("f_tau", "sensor_sigma_N", "sensor_delay_s", "human_mass_kg", "human_damping_Ns_per_m"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(_WHERE, name, v, ">= 0, finite")
        for name in ("sensor_rate_Hz", "initial_error_m", "stiff_arm_N_per_m"):
            v = float(getattr(self, name))
            if not v > 0:
                raise ConfigError(_WHERE, name, v, "> 0")
        if self.mode not in mg.MODES:
            raise ConfigError(_WHERE, "mode", self.mode, f"one of {mg.MODES}")
        if self.dead_zone_threshold not in ("norm", "per_axis"):
            raise ConfigError(_WHERE, "dead_zone_threshold", self.dead_zone_threshold, '"norm" or "per_axis"')
        if not 0 < float(self.error_ratio) < 1:
            raise ConfigError(_WHERE, "error_ratio", self.error_ratio, "0 < ratio < 1")
        if int(self.samples_per_waypoint) < 1:
            raise ConfigError(_WHERE, "samples_per_waypoint", self.samples_per_waypoint, "an integer >= 1")
        if int(self.n_iterations) < 1:
            raise ConfigError(_WHERE, "n_iterations", self.n_iterations, "an integer >= 1")
        for name in ("compliant", "tracking"):
            if not isinstance(getattr(self, name), mg.RobotImpedance):
                raise ConfigError(
                    _WHERE, name, getattr(self, name), "a RobotImpedance(mass_kg, stiffness_N_per_m, damping_Ns_per_m)"
                )
        # validates the sensor fields
        self.sensor()

    # derived ---------------------------------------------------------------------------------
    def K_matrix(self) -> np.ndarray:
        K = np.asarray(self.K_h, dtype=float)
        lam = np.asarray(self.lambda_, dtype=float)
        if K.ndim == 0:
            n = lam.shape[0] if lam.ndim >= 1 else 1
            return float(K) * np.eye(n)
        return K

    def lambda_matrix(self) -> np.ndarray:
        lam = np.asarray(self.lambda_, dtype=float)
        n = self.K_matrix().shape[0]
        if lam.ndim == 0:
            return float(lam) * np.eye(n)
        if lam.ndim == 1:
            return np.diag(lam)
        return lam

    @property
    def scalar(self) -> bool:
        return np.ndim(self.lambda_) == 0 and np.ndim(self.K_h) == 0

    def sensor(self) -> mg.ForceSensor:
        return mg.ForceSensor(
            rate_Hz=self.sensor_rate_Hz,
            delay_s=self.sensor_delay_s,
            pade_order=self.pade_order,
            cutoff_Hz=self.sensor_cutoff_Hz,
        )

    def human(self, k: float) -> mg.HumanArm:
        return mg.HumanArm(
            self.human_mass_kg,
            self.human_damping_Ns_per_m,
            float(k),
            self.human_contact_stiffness_N_per_m,
            self.human_contact_damping_Ns_per_m,
        )

    def with_provenance(self, src: dict) -> AnalysisParams:
        return dataclasses.replace(self, provenance=tuple(sorted((str(k), str(v)) for k, v in src.items())))

    def human_stiffnesses(self) -> list[float]:
        if self.human_stiffness_N_per_m is not None:
            return [float(self.human_stiffness_N_per_m)]
        return sorted({float(v) for v in np.linalg.eigvalsh(self.K_matrix())})


# --------------------------------------------------------------------------------------------
# JSON
# --------------------------------------------------------------------------------------------


def to_jsonable(x):
    """Convert to JSON-safe values: inf -> "inf"/"-inf", NaN -> None, arrays -> lists."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return to_jsonable(dataclasses.asdict(x))
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (complex, np.complexfloating)):
        if abs(x.imag) == 0.0:
            return to_jsonable(float(x.real))
        return [to_jsonable(float(x.real)), to_jsonable(float(x.imag))]
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(x, Path):
        return str(x)
    return x


# --------------------------------------------------------------------------------------------
# Pre-flight check
# --------------------------------------------------------------------------------------------


def check_convergence(lambda_, K_h, error_ratio: float = 0.05) -> tuple[bool, float, str]:
    """(converges, rho, message) for the ILC map E_{t+1} = (I - Lambda K_h) E_t.

    ``lambda_`` / ``K_h``: scalars (paper), per-axis vectors or matrices. ``rho`` is the spectral
    radius of I - Lambda K_h; converges iff rho < 1."""
    rho = cv.contraction(lambda_, K_h)
    lo, c_max = cv.stable_gain_scale_range(lambda_, K_h)
    scalar_lam = np.ndim(lambda_) == 0
    if np.ndim(lambda_) == 0 and np.ndim(K_h) == 0:
        lk = float(lambda_) * float(K_h)
        what = f"lambda*K_h = {lk:.6g}"
        rng = f"0 < lambda < {2.0 / float(K_h):.6g} for K_h = {float(K_h):.6g} N/m"
    else:
        what = "Lambda*K_h = matrix"
        rng = (
            f"0 < lambda < {float(lambda_) * c_max:.6g}"
            if scalar_lam
            else f"Lambda may be scaled by c in (0, {c_max:.6g})"
        )
    if rho < 1.0:
        it = cv.iterations_to_ratio(rho, error_ratio)
        msg = (
            f"ILC converges: rho(I - lambda K_h) = {rho:.6g} < 1 ({what}; admissible {rng}); "
            f"{it} iterations to reduce the waypoint error to {100 * error_ratio:g} %"
        )
        return True, rho, msg
    msg = (
        f"ILC DOES NOT CONVERGE: rho(I - lambda K_h) = {rho:.6g} >= 1 ({what}); "
        f"the waypoint error {'stays constant' if rho == 1.0 else 'grows'} every iteration; "
        f"admissible {rng}"
    )
    return False, rho, msg


# --------------------------------------------------------------------------------------------
# analyze
# --------------------------------------------------------------------------------------------


def _min_margin(ms: list[mg.Margins], field_: str) -> float:
    return float(min(getattr(m, field_) for m in ms))


def analyze(
    params: AnalysisParams | None = None, out_dir="analysis_report", stage: Callable[[str], None] | None = None
) -> dict:
    """Run the full analysis and write ``report.md``, ``analysis.json`` and PNGs to ``out_dir``.

    Returns the analysis dict (numbers as Python floats, ``math.inf`` for infinite margins).
    Top-level keys include ``lambda_Kh``, ``converges``, ``contraction_per_iteration``,
    ``lambda_range`` ([lo, hi], open interval of the scalar lambda, or of the scale factor on a
    matrix Lambda: see ``lambda_range_is_scale_factor``), ``gain_margin_dB``,
    ``phase_margin_deg``, ``delay_margin_s`` (of ``params.mode``; componentwise minimum over the
    human-stiffness eigen-directions), and sections ``robust`` (when an interval or set is given),
    ``dead_zone``, ``noise_floor``, ``margins`` (both modes), ``eq17``, ``figures``. ``stage`` is called
    with each of :data:`STAGES` as it starts."""
    say = stage or (lambda text: None)
    p = params or AnalysisParams()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    K = p.K_matrix()
    Lam = p.lambda_matrix()
    n = K.shape[0]
    warn: list[str] = []
    res: dict[str, Any] = {"mode": p.mode, "dimension": n}

    # ---- nominal convergence ------------------------------------------------------------------
    say(STAGES[0])
    mres = sym.matrix_ilc_analysis(Lam, K)
    rho = mres.spectral_radius
    converges = mres.converges
    lam_scalar = np.ndim(p.lambda_) == 0
    if p.scalar:
        res["lambda_Kh"] = float(p.lambda_) * float(p.K_h)
    else:
        res["lambda_Kh"] = mres.K_hat.tolist()
    eig = np.linalg.eigvals(mres.K_hat)
    res["lambda_Kh_eigenvalues"] = [complex(e) for e in eig]
    res["converges"] = bool(converges)
    res["contraction_per_iteration"] = rho
    _, c_max = cv.stable_gain_scale_range(Lam, K)
    if lam_scalar:
        res["lambda_range"] = [0.0, float(p.lambda_) * c_max]
        res["lambda_range_is_scale_factor"] = False
    else:
        res["lambda_range"] = [0.0, c_max]
        res["lambda_range_is_scale_factor"] = True
    iters = cv.iterations_to_ratio(rho, p.error_ratio)
    res["iterations_to_error_ratio"] = {"error_ratio": p.error_ratio, "iterations": iters}
    ok, _, msg = check_convergence(p.lambda_ if lam_scalar else Lam, p.K_h if np.ndim(p.K_h) == 0 else K, p.error_ratio)
    res["message"] = msg
    res["lyapunov"] = {
        "Q": np.eye(n),
        "P": mres.P,
        "P_min_eig": mres.P_min_eig,
        "delta_V": "-E^T Q E" if converges else "no SPD solution (rho >= 1)",
    }

    # ---- Eq. 17 -------------------------------------------------------------------------------
    e17 = sym.verify_eq17(min(n, 3))
    printed = sym.paper_eq17_printed_expansion_residual(1)
    res["eq17"] = {
        "scalar_identity_holds": e17.identically_zero,
        "casadi_simplify_alone_gives_zero": e17.simplify_structural_zero,
        "hessian_test_zero": e17.hessian_zero,
        "printed_middle_line_correct": printed.identically_zero,
        "printed_middle_line_residual": "-2 K^2 E^T P E (sign typo: - K^E^TPK^E should be + K^2 E^TPE)",
        "paper_formula_residual_P_identity": mres.paper_formula_residual_P_identity,
        "applies": bool(p.scalar or np.allclose(mres.K_hat, mres.K_hat[0, 0] * np.eye(n))),
    }

    # ---- robust -------------------------------------------------------------------------------
    unc: cv.StiffnessSet | cv.KhInterval | None = None
    if p.K_h_set is not None:
        unc = p.K_h_set
    elif p.K_h_interval is not None:
        unc = cv.KhInterval(*p.K_h_interval)
    if unc is not None:
        if not lam_scalar:
            warn.append("robust analysis uses the scalar learning rate lambda = mean(diag(Lambda))")
        lam_r = float(p.lambda_) if lam_scalar else float(np.mean(np.diag(Lam)))
        lo, hi = cv.eigen_bounds(unc)
        wc = cv.worst_case_contraction(lam_r, unc)
        lam_opt, rho_opt = cv.optimal_lambda(unc)
        res["robust"] = {
            "kind": "interval" if isinstance(unc, cv.KhInterval) else f"matrix set ({unc.shape}, {unc.m} directions)",
            "lambda": lam_r,
            "mu_lo": lo,
            "mu_hi": hi,
            "lambda_range": list(cv.robust_lambda_range(unc)),
            "worst_case_contraction": wc.rho,
            "worst_case_contraction_nlpsol": wc.rho_nlpsol,
            "worst_case_contraction_grid": wc.rho_grid,
            "worst_case_contraction_closed_form": wc.rho_closed_form,
            "worst_case_K_h": wc.K_worst,
            "robust_converges": wc.converges_for_all,
            "optimal_lambda": lam_opt,
            "optimal_contraction": rho_opt,
            "iterations_worst_case": cv.iterations_to_ratio(wc.rho, p.error_ratio),
        }

    # ---- dead zone and noise ------------------------------------------------------------------
    dz = cv.dead_zone_residual(p.f_tau, K if n > 1 else float(K[0, 0]), p.dead_zone_threshold)
    E0n = p.initial_error_m
    enter = 0 if dz.residual_norm_m >= E0n else cv.iterations_to_ratio(rho, dz.residual_norm_m / E0n)
    res["dead_zone"] = {
        "f_tau_N": p.f_tau,
        "threshold": p.dead_zone_threshold,
        "residual_band_m": dz.residual_band_m,
        "residual_norm_m": dz.residual_norm_m,
        "ilc_without_dead_zone_residual_m": 0.0,
        "iterations_to_enter_band_from_initial_error": enter,
        "initial_error_m": E0n,
    }
    if dz.residual_norm_m >= 0.5 * E0n:
        warn.append(
            f"dead-zone residual f_tau/K_h = {dz.residual_norm_m:.3g} m is comparable to the initial "
            f"error {E0n:.3g} m: an update gated by f_tau would barely learn"
        )
    nf = cv.noise_floor(Lam, K, p.sensor_sigma_N, p.samples_per_waypoint)
    res["noise_floor"] = {
        "sigma_N": p.sensor_sigma_N,
        "samples_per_waypoint": p.samples_per_waypoint,
        "stationary_variance_m2": (
            nf.closed_form_variance_m2 if nf.closed_form_variance_m2 is not None else np.diag(nf.covariance_m2)
        ),
        "stationary_covariance_m2": nf.covariance_m2,
        "stationary_std_m": nf.std_m,
        "rms_norm_m": nf.rms_norm_m,
        "force_std_N": nf.force_std_N,
    }

    # ---- interaction-loop margins -------------------------------------------------------------
    say(STAGES[1])
    sensor = p.sensor()
    robots = {"compliant": p.compliant, "tracking": p.tracking}
    ks = p.human_stiffnesses()
    margins: dict[str, Any] = {}
    figures: list[str] = []
    loops: dict[str, tuple[Any, float]] = {}  # mode -> (loop transfer function, k_h)
    for mode, robot in robots.items():
        per = []
        for k in ks:
            L = mg.interaction_loop(mode, robot, p.human(k), sensor, p.compliant_uses_measured_force)
            per.append(mg.loop_margins(L))
            loops.setdefault(mode, (L, k))
        crit_d = mg.critical_sensor_delay(
            mode, robot, p.human(max(ks)), sensor, 0.5, 51, p.compliant_uses_measured_force
        )
        crit_k = mg.critical_human_stiffness(
            mode, robot, p.human(max(ks)), sensor, 1e5, 61, p.compliant_uses_measured_force
        )
        crit_d_stiff = mg.critical_sensor_delay(
            mode, robot, p.human(p.stiff_arm_N_per_m), sensor, 0.5, 51, p.compliant_uses_measured_force
        )
        margins[mode] = {
            "robot": dataclasses.asdict(robot),
            "human_stiffness_N_per_m": ks,
            "per_direction": [m.to_dict() for m in per],
            "gain_margin_dB": _min_margin(per, "gain_margin_dB"),
            "phase_margin_deg": _min_margin(per, "phase_margin_deg"),
            "delay_margin_s": _min_margin(per, "delay_margin_s"),
            "stability_margin": _min_margin(per, "stability_margin"),
            "closed_loop_stable": all(m.closed_loop_stable for m in per),
            "sensor_in_loop": mode == "tracking" or p.compliant_uses_measured_force,
            "critical_sensor_delay_s": crit_d,
            "critical_human_stiffness_N_per_m": crit_k,
            "critical_sensor_delay_stiff_arm_s": crit_d_stiff,
            "loop": ("L = Y Z_h S" if p.compliant_uses_measured_force else "L = Y Z_h")
            if mode == "compliant"
            else "L = Y (1 - S) Z_h",
        }
    # ---- per loop: L_inf, crossovers, each delay where it acts ---------------------------------
    say(STAGES[2])
    ny_sensor = math.pi * p.sensor_rate_Hz
    for mode, robot in robots.items():
        sensed = margins[mode]["sensor_in_loop"]
        m0 = mg.loop_margins(
            mg.interaction_loop(mode, robot, p.human(ks[-1]), sensor, p.compliant_uses_measured_force),
            ny_sensor if sensed else math.pi / p.control_period_s,
        )
        margins[mode].update(
            L_inf=m0.L_inf,
            crossovers=[dataclasses.asdict(c) for c in m0.crossovers],
            warning=m0.warning,
            nyquist_rad_s=m0.nyquist_rad_s,
        )
        if m0.warning:
            warn.append(f"{mode}: {m0.warning}")
        locs = dl.location_margins(
            mode, robot, p.human(ks[-1]), sensor, p.compliant_uses_measured_force, 1.0 / p.control_period_s
        )
        margins[mode]["delays"] = {
            name: {
                "where": d["where"],
                "L_inf": d["margins"].L_inf,
                "delay_margin_s": d["margins"].delay_margin_s,
                "phase_margin_deg": d["margins"].phase_margin_deg,
                "gain_margin_dB": d["margins"].gain_margin_dB,
                "crossovers": [dataclasses.asdict(c) for c in d["margins"].crossovers],
                "warning": d["margins"].warning,
                "closed_loop_stable": d["margins"].closed_loop_stable,
            }
            for name, d in locs.items()
        }
        if p.robot_mass_range_kg is not None:
            rng = {}
            for H in p.robot_mass_range_kg:
                r2 = dataclasses.replace(robot, mass_kg=float(H))
                l2 = dl.location_margins(
                    mode, r2, p.human(ks[-1]), sensor, p.compliant_uses_measured_force, 1.0 / p.control_period_s
                )
                rng[f"{H:.4g}"] = {n: d["margins"].delay_margin_s for n, d in l2.items()}
            margins[mode]["delay_margin_over_H_e_s"] = rng
    say(STAGES[3])
    res["sampled_data"] = {
        mode: sd.sampled_data_summary(
            robot, p.human(ks[-1]), mode, p.control_period_s, p.sensor_rate_Hz, p.sensor_delay_s
        )
        for mode, robot in robots.items()
    }
    res["sampled_data"]["model"] = (
        f"exact ZOH discretisation at {1 / p.control_period_s:g} Hz control, "
        f"{p.sensor_rate_Hz:g} Hz sample-and-hold sensor (tracking), delays in samples"
    )
    for mode, sdm in res["sampled_data"].items():
        if isinstance(sdm, dict) and not sdm["stable"]:
            warn.append(
                f"sampled-data {mode} loop UNSTABLE: spectral radius {sdm['spectral_radius_per_step']:.6g} >= 1"
            )
    say(STAGES[4])
    res["proof"] = _proof(p, Lam, K, unc, robots, ks, sensor)
    res["provenance"] = dict(p.provenance)
    if p.robot_mass_range_kg is not None:  # the DART Sawyer's Lambda (x-y block eigenvalues) along the path
        res["robot_mass_range_kg"] = list(p.robot_mass_range_kg)
        res["robot_mass_worst_case_kg"] = robots[p.mode].mass_kg
    res["sensor"] = {
        "rate_Hz": p.sensor_rate_Hz,
        "transport_delay_s": p.sensor_delay_s,
        "effective_delay_s": sensor.effective_delay_s,
        "pade_order": p.pade_order,
        "cutoff_Hz": p.sensor_cutoff_Hz,
    }
    res["human"] = {"mass_kg": p.human_mass_kg, "damping_Ns_per_m": p.human_damping_Ns_per_m, "stiffness_N_per_m": ks}
    res["margins"] = margins
    top = margins[p.mode]
    res["gain_margin_dB"] = top["gain_margin_dB"]
    res["phase_margin_deg"] = top["phase_margin_deg"]
    res["delay_margin_s"] = top["delay_margin_s"]
    res["interaction_loop_stable"] = top["closed_loop_stable"]

    # ---- figures ------------------------------------------------------------------------------
    say(STAGES[5])
    for mode, (L, k) in loops.items():
        in_loop = margins[mode]["sensor_in_loop"]
        title = f"{mode} mode, k_h = {k:g} N/m, " + (
            f"sensor delay {sensor.effective_delay_s * 1e3:.3g} ms" if in_loop else "sensor not in the loop"
        )
        mm = mg.loop_margins(L)
        if not np.all(np.asarray(L.num[0][0]) == 0):
            figures.append(mg.plot_bode(L, out / f"bode_{mode}.png", title, mm).name)
            figures.append(mg.plot_nyquist(L, out / f"nyquist_{mode}.png", title, mm).name)
    k_sweep = np.logspace(0.0, 5.0, 31)
    sweeps_k = {
        mode: mg.sweep_human_stiffness(mode, r, p.human(ks[0]), sensor, k_sweep, p.compliant_uses_measured_force)
        for mode, r in robots.items()
    }
    figures.append(
        mg.plot_margin_sweep(
            k_sweep,
            sweeps_k,
            out / "margins_vs_human_stiffness.png",
            "human stiffness k_h [N/m]",
            f"sensor delay {sensor.effective_delay_s * 1e3:.3g} ms",
        ).name
    )
    d_sweep = np.linspace(0.0, 0.2, 21)
    sweeps_d = {}
    for mode, r in robots.items():
        sweeps_d[f"{mode} k_h={ks[-1]:g}"] = mg.sweep_sensor_delay(
            mode, r, p.human(ks[-1]), sensor, d_sweep, p.compliant_uses_measured_force
        )
        sweeps_d[f"{mode} k_h={p.stiff_arm_N_per_m:g}"] = mg.sweep_sensor_delay(
            mode, r, p.human(p.stiff_arm_N_per_m), sensor, d_sweep, p.compliant_uses_measured_force
        )
    figures.append(
        mg.plot_margin_sweep(
            d_sweep,
            sweeps_d,
            out / "margins_vs_sensor_delay.png",
            "sensor transport delay [s] (+ half sample)",
            "",
            logx=False,
        ).name
    )
    res["sweeps"] = {
        "human_stiffness_N_per_m": k_sweep,
        "vs_human_stiffness": {m: [x.to_dict() for x in v] for m, v in sweeps_k.items()},
        "sensor_delay_s": d_sweep,
        "vs_sensor_delay": {m: [x.to_dict() for x in v] for m, v in sweeps_d.items()},
    }
    figures.append(render.plot_convergence(p, Lam, K, rho, dz, nf, out / "convergence.png"))
    figures.append(render.plot_contraction(p, K, unc, out / "contraction_vs_lambda.png"))
    res["figures"] = figures
    res["warnings"] = warn

    (out / "analysis.json").write_text(json.dumps(to_jsonable(res), indent=2) + "\n")
    (out / "report.md").write_text(render.markdown(p, res, mres, sensor))
    return res


def _proof(p: AnalysisParams, Lam, K, unc, robots, ks, sensor) -> dict:
    """Section "the proof beyond the scalar case" (:mod:`.proof`)."""
    out: dict[str, Any] = {}
    out["transient_growth"] = pf.transient_growth(Lam, K, p.error_ratio)
    out["inverse_lambda_certificate"] = pf.inverse_lambda_certificate(Lam, K)
    if unc is not None:
        if isinstance(unc, cv.KhInterval):
            n = K.shape[0]
            samples = [k * np.eye(n) for k in np.linspace(unc.k_lo, unc.k_hi, 9)]
        else:
            rng = np.random.default_rng(p.seed)
            samples = (
                [unc.matrix(d) for d in unc.vertices()]
                if unc.shape == "box"
                else [unc.matrix(v / np.linalg.norm(v)) for v in rng.standard_normal((64, unc.m))]
            )
        Lam_set = Lam if Lam.shape == samples[0].shape else float(Lam[0, 0]) * np.eye(samples[0].shape[0])
        out["common_lyapunov"] = pf.common_lyapunov(Lam_set, samples)
        if isinstance(unc, cv.KhInterval):
            verts, kind = [unc.k_lo * np.eye(n), unc.k_hi * np.eye(n)], "interval end points"
        elif unc.shape == "box":
            verts, kind = samples, "box vertices"
        else:  # the ball |delta|_2 <= 1 lies in the box |delta_i| <= 1: its vertices (conservative)
            verts, kind = (
                [unc.matrix(d) for d in cv.StiffnessSet(unc.K0, unc.directions, "box").vertices()],
                "vertices of the box around the ball (conservative)",
            )
        lm = lmi.common_lyapunov_lmi(Lam_set, verts, exact_hull=not kind.endswith("(conservative)"))
        lm["vertex_kind"] = kind
        out["common_lyapunov_lmi"] = lm
    lam = float(np.mean(np.diag(Lam)))
    mode_robot = robots[p.mode]
    if p.waypoint_count and p.waypoint_spacing_m and p.planner_speed_m_per_s:
        out["lifted_map"] = pf.lifted_map(
            mode_robot,
            p.human(ks[-1]),
            lam,
            float(np.max(np.linalg.eigvalsh(K))),
            p.waypoint_spacing_m,
            p.waypoint_count,
            p.planner_speed_m_per_s,
        )
        out["lifted_map"].pop("G")
    rho = out["transient_growth"]["spectral_radius"]
    if p.adam_alpha_m is not None:
        out["adam"] = pf.adam_step_bound(p.adam_alpha_m, p.adam_beta1, p.adam_beta2, p.max_replans_per_segment, rho)
        out["adam"]["per_waypoint_per_iteration_m"] = out["adam"]["per_iteration_m"]
    out["passivity"] = {mode: pf.passivity(r, mode, p.sensor_delay_s, p.sensor_rate_Hz) for mode, r in robots.items()}
    hm = [0.5, 1.5, 3.0]
    hd = [5.0, 20.0, 40.0]
    h0 = p.human(ks[-1])
    rows = []
    for m_h in hm:
        for d_h in hd:
            h = dataclasses.replace(h0, mass_kg=m_h, damping_Ns_per_m=d_h)
            row: dict[str, Any] = {"human_mass_kg": m_h, "human_damping_Ns_per_m": d_h}
            for mode, r in robots.items():
                locs = dl.location_margins(mode, r, h, sensor, p.compliant_uses_measured_force, 1 / p.control_period_s)
                row[mode] = {n: d["margins"].delay_margin_s for n, d in locs.items()}
                row[mode]["stable"] = all(d["margins"].closed_loop_stable for d in locs.values())
            rows.append(row)
    out["human_mass_damping"] = rows
    return out
