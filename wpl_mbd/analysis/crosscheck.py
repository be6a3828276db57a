"""Predictions of the ILC analysis beside co-simulated ILC-only runs on the spring human.

Three checks, each a prediction and a measurement:

1. contraction per iteration, rho = |1 - lambda K_h| (Eq. 15), against the measured ratio
   ||E_{t+1}|| / ||E_t|| of the spatial-ILC waypoint errors;
2. divergence just outside the region (lambda K_h = ``divergent_lambda_Kh`` > 2): predicted
   growth |1 - lambda K_h| per iteration, measured the same way;
3. the noise floor: with Gaussian force noise sigma at the controller's input and W_0 on the
   desired path, the stationary std of E is sqrt(lambda sigma^2 / (K_h (2 - lambda K_h))) on an
   axis where the human is a spring, against the std of the measured lateral waypoint errors
   after a burn-in (learning on y only);
4. where the scalar-K_h assumption breaks: the same_x spring human has no stiffness along x, so
   with x learned too the waypoints random-walk in x: std after t iterations sqrt(t) lambda sigma.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..assembly import run_method
from ..config.scenario import Scenario
from .convergence import noise_floor

#: what :func:`crosscheck` reports to its ``stage`` callback, in this order
STAGES = (
    "contraction per iteration (an ILC run)",
    "divergence outside the region (an ILC run)",
    "noise floor (an ILC run with force noise)",
    "x random walk where scalar K_h breaks (an ILC run)",
)


def _errors(run, path) -> list[np.ndarray]:
    """E_t per iteration: lateral error of the reference waypoints W_t (m)."""
    return [r.summary.waypoints[:, 1] - path.y(r.summary.waypoints[:, 0]) for r in run.records]


def _with(scenario: Scenario, iterations: int, learning_rate: float | None = None, axes=None) -> Scenario:
    update: dict[str, object] = {"scenario": scenario.scenario.model_copy(update={"iterations": iterations})}
    if axes is not None:
        update["learning"] = scenario.learning.model_copy(update={"axes": tuple(axes)})
    if learning_rate is not None:
        update["spatial_ilc"] = scenario.spatial_ilc.model_copy(update={"learning_rate_m_per_N": learning_rate})
    return scenario.model_copy(update=update)


def _ratios(errors: list[np.ndarray]) -> list[float]:
    return [float(np.linalg.norm(b) / np.linalg.norm(a)) for a, b in zip(errors, errors[1:])]


def crosscheck(
    scenario: Scenario,
    iterations: int = 6,
    divergent_lambda_Kh: float = 2.05,
    noise_iterations: int = 40,
    burn_in: int = 10,
    sigma_N: float | None = None,
    stage: Callable[[str], None] | None = None,
) -> dict:
    """Run the checks on ``scenario`` (its spring human K_h, spatial-ILC lambda); ``stage`` is called with
    each of :data:`STAGES` as it starts."""
    say = stage or (lambda text: None)
    path = scenario.path.geometry()
    k = scenario.human.stiffness_N_per_m
    lam = scenario.spatial_ilc.learning_rate_m_per_N
    sigma = scenario.analysis.sensor_sigma_N if sigma_N is None else sigma_N
    out: dict = {"K_h_N_per_m": k, "lambda_m_per_N": lam, "lambda_Kh": lam * k}

    say(STAGES[0])
    run = run_method(_with(scenario, iterations), "ilc")
    measured = _ratios(_errors(run, path))
    predicted = abs(1 - lam * k)
    out["contraction"] = {
        "predicted": predicted,
        "measured": measured,
        "max_relative_difference": max(abs(m - predicted) / predicted for m in measured),
    }

    say(STAGES[1])
    lam_div = divergent_lambda_Kh / k
    run = run_method(_with(scenario, min(iterations, 5), lam_div), "ilc")
    errors = _errors(run, path)
    measured = _ratios(errors)
    predicted = abs(1 - lam_div * k)
    out["divergence"] = {
        "lambda_Kh": divergent_lambda_Kh,
        "predicted_growth": predicted,
        "measured_growth": measured,
        "max_relative_difference": max(abs(m - predicted) / predicted for m in measured),
        "error_norm_m": [float(np.linalg.norm(e)) for e in errors],
        "diverges": bool(all(m > 1 for m in measured)),
    }

    say(STAGES[2])
    dense = path.points(int(round((path.x_end_m - path.x_start_m) / scenario.spatial_ilc.spacing_m)) + 1)
    run = run_method(
        _with(scenario, noise_iterations, axes=("y",)), "ilc", force_noise_sigma_N=sigma, initial_waypoints=dense
    )
    stacked = np.array(_errors(run, path)[burn_in:])
    inner = stacked[:, 1:-1]  # the end points sit on the path's ends
    variance = noise_floor(lam, k, sigma).closed_form_variance_m2
    assert variance is not None  # scalar lambda and K_h: the closed form exists
    predicted_std = float(math.sqrt(variance))
    measured_std = float(inner.std())
    samples = inner.size
    out["noise_floor"] = {
        "sigma_N": sigma,
        "predicted_std_m": predicted_std,
        "measured_std_m": measured_std,
        "relative_difference": abs(measured_std - predicted_std) / predicted_std,
        "samples": samples,
        "iterations_used": [burn_in + 1, noise_iterations],
    }

    say(STAGES[3])
    run = run_method(
        _with(scenario, noise_iterations, axes=("x", "y")), "ilc", force_noise_sigma_N=sigma, initial_waypoints=dense
    )
    w0 = run.records[0].summary.waypoints
    last = run.records[-1].summary.next_waypoints[1:-1, 0] - w0[1:-1, 0]  # W_{T+1} - W_0 in x
    t = len(run.records)
    out["x_random_walk"] = {
        "iterations": t,
        "predicted_std_m": math.sqrt(t) * lam * sigma,
        "measured_std_m": float(last.std()),
        "samples": int(last.size),
    }
    out["x_random_walk"]["relative_difference"] = (
        abs(out["x_random_walk"]["measured_std_m"] - out["x_random_walk"]["predicted_std_m"])
        / out["x_random_walk"]["predicted_std_m"]
    )
    return out


def crosscheck_markdown(name: str, r: dict) -> str:
    c, d, n = r["contraction"], r["divergence"], r["noise_floor"]
    fmt = lambda xs: ", ".join(f"{x:.6f}" for x in xs)  # noqa: E731
    return "\n".join(
        [
            f"# {name}: analysis predictions beside co-simulation (spatial ILC, spring human)",
            "",
            f"K_h = {r['K_h_N_per_m']} N/m, lambda = {r['lambda_m_per_N']} m/N, lambda K_h = {r['lambda_Kh']:.6g}.",
            "",
            "| check | predicted | measured (co-simulation) | relative difference |",
            "|---|---|---|---|",
            f"| contraction per iteration, ||E_t+1|| / ||E_t|| | {c['predicted']:.6f} | {fmt(c['measured'])} | "
            f"{c['max_relative_difference']:.2e} (max) |",
            f"| growth per iteration at lambda K_h = {d['lambda_Kh']} | {d['predicted_growth']:.6f} | "
            f"{fmt(d['measured_growth'])} | {d['max_relative_difference']:.2e} (max) |",
            f"| noise floor: std of E with sigma = {n['sigma_N']} N | {n['predicted_std_m'] * 1e3:.4f} mm | "
            f"{n['measured_std_m'] * 1e3:.4f} mm ({n['samples']} samples, iterations "
            f"{n['iterations_used'][0]}-{n['iterations_used'][1]}) | {n['relative_difference']:.2%} |",
            f"| where scalar K_h breaks: x random walk after {r['x_random_walk']['iterations']} iterations "
            f"(same_x human: no stiffness along x) | {r['x_random_walk']['predicted_std_m'] * 1e3:.4f} mm | "
            f"{r['x_random_walk']['measured_std_m'] * 1e3:.4f} mm | {r['x_random_walk']['relative_difference']:.2%} |",
            "",
            f"Divergence observed where predicted: {'yes' if d['diverges'] else 'NO'} "
            f"(||E_t|| = {fmt(d['error_norm_m'])} m).",
            "",
        ]
    )


def write_crosscheck(name: str, r: dict, out_dir: Path) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "crosscheck.json").write_text(json.dumps(r, indent=2) + "\n")
    path = out / "crosscheck.md"
    path.write_text(crosscheck_markdown(name, r))
    return path
