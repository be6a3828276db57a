"""Model-based analysis of the waypoint ILC and of the physical interaction loop.

* :mod:`.ilc_symbolic`: CasADi derivation of E_(t+1) = (I - Lambda K_h) E_t, proof of the paper's
  Eq. 17 for scalar K_h, its matrix generalisation and a non-commuting counterexample.
* :mod:`.convergence`: robust lambda range / worst-case contraction (nlpsol) for an interval or a
  set of stiffness matrices, iterations to a given error ratio, dead-zone residual, noise floor.
* :mod:`.margins`: gain / phase / delay margins of the interaction loop (python-control) in
  compliant and tracking modes, sweeps, Bode and Nyquist figures.
* :mod:`.report`: :func:`analyze` (report.md + analysis.json + PNGs) and :func:`check_convergence`.
"""

from .convergence import (
    DeadZoneResult,
    KhInterval,
    NoiseFloor,
    StiffnessSet,
    WorstCase,
    contraction,
    dead_zone_residual,
    eigen_bounds,
    iterations_to_ratio,
    noise_floor,
    optimal_lambda,
    robust_lambda_range,
    simulate_ilc,
    stable_gain_scale_range,
    worst_case_contraction,
    worst_case_contraction_closed_form,
)
from .ilc_symbolic import (
    ErrorMap,
    IdentityCheck,
    MatrixILCResult,
    NonCommutingCounterexample,
    commutator_identity_check,
    derive_error_map,
    expand_polynomial,
    lyapunov_P,
    lyapunov_delta_V,
    matrix_ilc_analysis,
    non_commuting_counterexample,
    paper_delta_V,
    paper_eq17_printed_expansion_residual,
    paper_formula_residual,
    paper_formula_residual_matrix,
    spectral_radius,
    true_delta_V,
    verify_eq17,
)
from .margins import (
    MODES,
    ForceSensor,
    HumanArm,
    Margins,
    RobotImpedance,
    critical_human_stiffness,
    critical_sensor_delay,
    delay_tf,
    interaction_loop,
    loop_margins,
    mode_margins,
    sweep_human_stiffness,
    sweep_sensor_delay,
)
from .report import AnalysisParams, analyze, check_convergence, to_jsonable

__all__ = [
    "AnalysisParams", "DeadZoneResult", "ErrorMap", "ForceSensor", "HumanArm", "IdentityCheck", "KhInterval",
    "MODES", "Margins", "MatrixILCResult", "NoiseFloor", "NonCommutingCounterexample", "RobotImpedance",
    "StiffnessSet", "WorstCase", "analyze", "check_convergence", "commutator_identity_check", "contraction",
    "critical_human_stiffness", "critical_sensor_delay", "dead_zone_residual", "delay_tf", "derive_error_map",
    "eigen_bounds", "expand_polynomial", "interaction_loop", "iterations_to_ratio", "loop_margins",
    "lyapunov_P", "lyapunov_delta_V", "matrix_ilc_analysis", "mode_margins", "noise_floor",
    "non_commuting_counterexample", "optimal_lambda", "paper_delta_V", "paper_eq17_printed_expansion_residual",
    "paper_formula_residual", "paper_formula_residual_matrix", "robust_lambda_range", "simulate_ilc",
    "spectral_radius", "stable_gain_scale_range", "sweep_human_stiffness", "sweep_sensor_delay", "to_jsonable",
    "true_delta_V", "verify_eq17", "worst_case_contraction", "worst_case_contraction_closed_form",
]
