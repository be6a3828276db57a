"""Benchmark of wpl_mbd.analysis: timings of each stage and the paper-default results.

Usage: python benchmarks/analysis.py [--out DIR] [--repeat N]

Prints one line per stage (best of N wall times) and the key numbers for the paper's Table I
defaults (lambda = 0.015, K_h = 10 N/m, f_tau = 1 N) with K_h uncertain in [5, 20] N/m; the last
line is the headline figure (full ``analyze()`` wall time).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from wpl_mbd.analysis import (  # noqa: E402
    AnalysisParams,
    ForceSensor,
    HumanArm,
    StiffnessSet,
    analyze,
    derive_error_map,
    mode_margins,
    non_commuting_counterexample,
    sweep_human_stiffness,
    verify_eq17,
    worst_case_contraction,
)


def _best(fn, repeat: int) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _f(v) -> str:
    return "inf" if isinstance(v, float) and math.isinf(v) else f"{v:.4g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="report directory (default: a temporary directory)")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    params = AnalysisParams(K_h_interval=(5.0, 20.0))
    rows = []

    t, _ = _best(lambda: [verify_eq17(n) for n in (1, 2, 3)], a.repeat)
    rows.append(("symbolic Eq. 17 proof, n = 1, 2, 3", t))
    t, _ = _best(lambda: [derive_error_map(n, "matrix", "full") for n in (1, 2, 3)], a.repeat)
    rows.append(("symbolic error map, matrix K_h, full Lambda, n = 1..3", t))
    t, _ = _best(non_commuting_counterexample, a.repeat)
    rows.append(("non-commuting counterexample", t))
    t, wc_i = _best(lambda: worst_case_contraction(0.015, (5.0, 20.0)), a.repeat)
    rows.append(("nlpsol worst case, interval", t))
    S3 = StiffnessSet.ellipsoid(np.diag([10.0, 12.0, 8.0]) + 2.0 * (np.ones((3, 3)) - np.eye(3)), 0.25 * np.eye(6))
    t, wc_s = _best(lambda: worst_case_contraction(0.05, S3), a.repeat)
    rows.append(("nlpsol worst case, 3x3 ellipsoid (6 directions)", t))
    sensor = ForceSensor(params.sensor_rate_Hz, params.sensor_delay_s, params.pade_order)
    human = HumanArm(params.human_mass_kg, params.human_damping_Ns_per_m, 10.0)
    t, m_modes = _best(
        lambda: {m: mode_margins(m, getattr(params, m), human, sensor) for m in ("compliant", "tracking")}, a.repeat
    )
    rows.append(("margins, both modes", t))
    t, _ = _best(
        lambda: sweep_human_stiffness("tracking", params.tracking, human, sensor, np.logspace(0, 5, 31)), a.repeat
    )
    rows.append(("margin sweep, 31 stiffness values", t))

    out = a.out or tempfile.mkdtemp(prefix="wpl_analysis_")

    def run():
        return out, analyze(params, out)

    t_an, (out_dir, res) = _best(run, a.repeat)
    rows.append(("analyze() end to end (report.md, analysis.json, 8 PNGs)", t_an))

    w = max(len(r[0]) for r in rows)
    print("stage".ljust(w), " best wall time [s]")
    for name, t in rows:
        print(name.ljust(w), f" {t:8.3f}")
    print()
    print(
        f"paper defaults: lambda K_h = {res['lambda_Kh']:.4g}, converges = {res['converges']}, "
        f"rho = {res['contraction_per_iteration']:.4g}, lambda range = ({res['lambda_range'][0]:g}, "
        f"{res['lambda_range'][1]:.4g}), iterations to 5 % = {res['iterations_to_error_ratio']['iterations']}"
    )
    rb = res["robust"]
    print(
        f"K_h in [5, 20] N/m: robust lambda < {rb['lambda_range'][1]:.4g}, worst-case rho = "
        f"{rb['worst_case_contraction']:.4g} (nlpsol {wc_i.rho_nlpsol:.6g}, grid {wc_i.rho_grid:.6g}), "
        f"optimal lambda = {rb['optimal_lambda']:.4g} (rho {rb['optimal_contraction']:.4g})"
    )
    print(
        f"3x3 ellipsoid at lambda 0.05: worst-case rho nlpsol {wc_s.rho_nlpsol:.6g}, grid {wc_s.rho_grid:.6g}, "
        f"closed form {wc_s.rho_closed_form:.6g}"
    )
    print(
        f"dead-zone residual f_tau/K_h = {res['dead_zone']['residual_norm_m']:.4g} m; noise floor (sigma "
        f"{params.sensor_sigma_N} N) = {res['noise_floor']['rms_norm_m']:.4g} m rms"
    )
    for mode, m in res["margins"].items():
        print(
            f"{mode:9s}: GM {_f(m['gain_margin_dB'])} dB, PM {_f(m['phase_margin_deg'])} deg, "
            f"DM {_f(m['delay_margin_s'])} s, stable {m['closed_loop_stable']}, critical sensor delay "
            f"{_f(m['critical_sensor_delay_s'])} s (k_h = {params.stiff_arm_N_per_m:g} N/m: "
            f"{_f(m['critical_sensor_delay_stiff_arm_s'])} s)"
        )
    print(f"report: {out_dir}")
    print(f"BENCHMARK analysis: analyze() = {t_an:.3f} s (best of {a.repeat})")

    # the full command on the experiment scenario, as a user runs it (process start included)
    import os
    import subprocess
    import sys
    import time

    load = os.getloadavg()[0]
    for target in ("paper-experiment", "models/systems/paper-experiment.toml"):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            cpu0 = os.times()
            subprocess.run(
                [sys.executable, "-m", "wpl_mbd.cli", "analyze", target, "--out", tmp],
                check=False,
                capture_output=True,
                cwd=Path(__file__).resolve().parents[1],
            )
            full = time.perf_counter() - start
            cpu1 = os.times()
            cpu = (cpu1.children_user - cpu0.children_user) + (cpu1.children_system - cpu0.children_system)
        print(
            f"BENCHMARK analysis: `wpl-mbd analyze {target}` = {full:.2f} s wall, {cpu:.2f} s CPU "
            f"(whole command, one run; load average {load:.1f} on {os.cpu_count()} cores"
            f"{': UNDER LOAD, wall time not representative' if load > 1.0 else ''})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
