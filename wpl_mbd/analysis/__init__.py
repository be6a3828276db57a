"""Model-based analysis of the waypoint ILC and of the physical interaction loop.

* :mod:`.ilc_symbolic`: CasADi derivation of E_(t+1) = (I - Lambda K_h) E_t, proof of the paper's
  Eq. 17 for scalar K_h, its matrix generalisation and a non-commuting counterexample.
* :mod:`.convergence`: robust lambda range / worst-case contraction (nlpsol) for an interval or a
  set of stiffness matrices, iterations to a given error ratio, dead-zone residual, noise floor.
* :mod:`.margins`: gain / phase / delay margins of the interaction loop (python-control) in
  compliant and tracking modes, sweeps, Bode and Nyquist figures.
* :mod:`.delays`: each delay where it acts (human force, robot impedance force, measured force,
  human reaction) with its own loop and margin; :mod:`.time_domain`: the delay-line check.
* :mod:`.sampled_data`: the exact sampled-data model (1 kHz control, sensor sample-and-hold,
  delays in samples): spectral radius, gain margins, critical delays.
* :mod:`.proof`: transient growth, the Lambda^-1 certificate, common Lyapunov function, lifted
  map with the planner, Adam step bound, passivity.
* :mod:`.from_scenario`, :mod:`.from_system_file`: the inputs, from a scenario or from a system
  file's components (with where each value came from).
* :mod:`.report`: :func:`analyze` (computes; report.md + analysis.json + PNGs via :mod:`.render`)
  and :func:`check_convergence`.
* :mod:`.crosscheck`, :mod:`.crosscheck_system`: predictions beside runs (scenario; co-simulated system).
See docs/analysis.md for the meaning, assumptions and conventions of every figure.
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
    lyapunov_delta_V,
    lyapunov_P,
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
    "AnalysisParams",
    "DeadZoneResult",
    "ErrorMap",
    "ForceSensor",
    "HumanArm",
    "IdentityCheck",
    "KhInterval",
    "MODES",
    "Margins",
    "MatrixILCResult",
    "NoiseFloor",
    "NonCommutingCounterexample",
    "RobotImpedance",
    "StiffnessSet",
    "WorstCase",
    "analyze",
    "check_convergence",
    "commutator_identity_check",
    "contraction",
    "critical_human_stiffness",
    "critical_sensor_delay",
    "dead_zone_residual",
    "delay_tf",
    "derive_error_map",
    "eigen_bounds",
    "expand_polynomial",
    "interaction_loop",
    "iterations_to_ratio",
    "loop_margins",
    "lyapunov_P",
    "lyapunov_delta_V",
    "matrix_ilc_analysis",
    "mode_margins",
    "noise_floor",
    "non_commuting_counterexample",
    "optimal_lambda",
    "paper_delta_V",
    "paper_eq17_printed_expansion_residual",
    "paper_formula_residual",
    "paper_formula_residual_matrix",
    "robust_lambda_range",
    "simulate_ilc",
    "spectral_radius",
    "stable_gain_scale_range",
    "sweep_human_stiffness",
    "sweep_sensor_delay",
    "to_jsonable",
    "true_delta_V",
    "verify_eq17",
    "worst_case_contraction",
    "worst_case_contraction_closed_form",
]
