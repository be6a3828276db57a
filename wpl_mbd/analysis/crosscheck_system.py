"""Predictions of the analysis held against the co-simulated system of a system file.

The components are the system file's own (the DART Sawyer with its gains, the human and sensor
FMUs with their parameters, the scenario's path), run by the co-simulation master at the
file's step. Three predictions, each a row: predicted, measured, relative difference, verdict
(agree within ``tolerance``, else the row says why the two differ):

1. ILC contraction per iteration: from each measured W_t, Eq. 12 with the arrival forces of the
   linear robot-human model driven by the planner and the follow-mode human
   (:func:`.proof.arrival_forces`: the dampers' share included; the static |1 - lambda K_h| is
   listed beside it), against ||E_(t+1)|| / ||E_t|| of Eq. 12 run alone (Adam off: f_tau = 1e6 N)
   on the first quarter of the path (11 waypoints), four iterations.
2. Closed interaction-loop poles: a force step along the eigenvector of the x-y block of Lambda
   with the larger eigenvalue at the start pose (the robot holds its reference; the human in
   time mode, an isotropic impedance); the predicted dominant pole pair of R Zd + Zn = 0 with
   H_e = that eigenvalue against a damped sinusoid fitted to the tail of the response.
3. Critical delay: (a) the human reaction delay (msd_human_delayed, follow mode): predicted stable
   for every delay when max |L_reaction| < 1, checked by runs at growing reaction_delay_s with an
   x force step; (b) a finite one: the robot in tracking mode cancelling the F/T reading, a stiff
   spring human (``stiff_spring_N_per_m``) along y: the sampled-data critical sensor delay against
   bisection on the ft_sensor's ``delay_s`` (runs of ``run_s``; unstable = the response envelope
   grows).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import curve_fit

from ..assembly import BuiltSystem, scenario_bindings
from ..components.protocol import Component, ComponentDescription, Port
from ..config.system_file import load_system_file
from ..cosim import Connection, Master, System
from . import delays as dl
from . import margins as mg
from . import proof as pf
from . import sampled_data as sd
from .from_system_file import system_analysis_params

AXES = ("x", "y", "z")

#: what :func:`crosscheck_system` reports to its ``stage`` callback, in this order
STAGES = (
    "reading the system's components (DART task-space mass along the path)",
    "ILC contraction (a co-simulated run, 4 iterations)",
    "closed interaction-loop poles (a force-step run)",
    "critical delays (runs at growing delays, bisection)",
)


class ForceStepBench(Component):
    """Holds the robot's reference at ``ref_m`` and adds a force step ``step_N`` (from ``t_step_s``)
    to the human's force on its way to the robot; feedthrough force_in -> force_out."""

    description = ComponentDescription(
        kind="force_step_bench",
        inputs=tuple(Port(f"in_force_{a}_N", "N", f"human force {a}", 0.0) for a in AXES),
        outputs=(
            *(Port(f"ref_pos_{a}_m", "m", f"held reference {a}") for a in AXES),
            *(Port(f"force_{a}_N", "N", f"human force + step {a}") for a in AXES),
        ),
        feedthrough=frozenset((f"in_force_{a}_N", f"force_{a}_N") for a in AXES),
        description="reference hold and force step for crosscheck runs",
    )

    def __init__(self, name: str, ref_m, step_N, t_step_s: float = 0.05) -> None:
        super().__init__(name)
        self.ref, self.step, self.t_step = np.asarray(ref_m, float), np.asarray(step_N, float), float(t_step_s)
        self.t = 0.0
        self.f = np.zeros(3)

    def initialize(self, t0: float) -> None:
        self.t = t0

    def set_inputs(self, values) -> None:
        for i, a in enumerate(AXES):
            if f"in_force_{a}_N" in values:
                self.f[i] = float(values[f"in_force_{a}_N"])

    def get_outputs(self) -> dict:
        f = self.f + (self.step if self.t >= self.t_step else 0.0)
        out = {f"ref_pos_{a}_m": float(self.ref[i]) for i, a in enumerate(AXES)}
        out.update({f"force_{a}_N": float(f[i]) for i, a in enumerate(AXES)})
        return out

    def do_step(self, t: float, h: float) -> None:
        self.t = t + h


def _bench_run(
    system_file: Path,
    robot_over: dict,
    human_model: str,
    human_over: dict,
    step_N,
    run_s: float,
    sensor_over: dict | None = None,
    track: bool = False,
    start_m=None,
) -> np.ndarray:
    """Run robot + human (+ sensor) + bench for ``run_s``; returns (t, pos xyz) rows at every step."""
    from ..components.dart_sawyer import DartSawyer
    from ..components.fmu import FmuComponent

    spec, scen_path = load_system_file(system_file)
    from ..config.scenario import load_scenario

    assert scen_path is not None  # the system files checked here name their scenario

    scenario = load_scenario(scen_path)
    bind = scenario_bindings(scenario)
    if start_m is not None:
        bind.update({f"start_{a}_m": float(v) for a, v in zip(AXES, start_m)})
    rp = dict(spec.components["robot"].parameters)
    rp.update({k: v for k, v in bind.items() if k.startswith("start_")})
    rp.update(robot_over)
    robot = DartSawyer("robot", **rp)
    human = FmuComponent("human", human_model)
    declared = [p.name for p in human.description.parameters]
    hp = {k: v for k, v in bind.items() if k in declared}
    if spec.components["human"].model == human_model:
        hp.update(spec.components["human"].parameters)
    hp.update(human_over)
    human.set_parameters(hp)
    start = np.array([bind["start_x_m"], bind["start_y_m"], bind["start_z_m"]])
    bench = ForceStepBench("bench", start, step_N)
    comps = [robot, human, bench]
    conns = [Connection(f"robot.pos_{a}_m", f"human.pos_{a}_m") for a in AXES]
    if "vel_x_m_per_s" in human.description.input_names:
        conns += [Connection(f"robot.vel_{a}_m_per_s", f"human.vel_{a}_m_per_s") for a in AXES]
    conns += [Connection(f"human.force_{a}_N", f"bench.in_force_{a}_N") for a in AXES]
    conns += [Connection(f"bench.force_{a}_N", f"robot.ext_force_{a}_N") for a in AXES]
    conns += [Connection(f"bench.ref_pos_{a}_m", f"robot.ref_pos_{a}_m") for a in AXES]
    if track:
        sensor = FmuComponent("sensor", "ft_sensor")
        sp = dict(spec.components["sensor"].parameters)
        sp.update(sensor_over or {})
        sensor.set_parameters(sp)
        comps.append(sensor)
        conns += [Connection(f"bench.force_{a}_N", f"sensor.force_{a}_N") for a in AXES]
        conns += [Connection(f"sensor.measured_force_{a}_N", f"robot.meas_force_{a}_N") for a in AXES]
    system = System(comps, conns, file=str(system_file))
    h = spec.system.step_s
    master = Master(system, h, record_every=1)
    master.initialize(0.0)
    try:
        n = int(round(run_s / h))
        t, pos = np.zeros(n), np.zeros((n, 3))
        for k in range(n):
            master.step()
            out = robot.get_outputs()
            t[k] = master.t
            pos[k] = [out["pos_x_m"], out["pos_y_m"], out["pos_z_m"]]
            if not np.all(np.isfinite(pos[k])) or np.max(np.abs(pos[k] - start)) > 0.5:
                return np.column_stack([t[: k + 1], pos[: k + 1]])
    except Exception:  # diverged (DART state not finite): the record so far
        return np.column_stack([t[:k], pos[:k]])
    finally:
        master.terminate()
    return np.column_stack([t, pos])


def _row(name, predicted, measured, tol, why=""):
    rel = abs(measured - predicted) / abs(predicted) if predicted not in (0, None) and np.isfinite(predicted) else None
    ok = rel is not None and rel <= tol
    return {
        "check": name,
        "predicted": predicted,
        "measured": measured,
        "relative_difference": rel,
        "verdict": "agree" if ok else ("differ: " + why if why else "differ"),
        "agree": ok,
    }


def check_ilc_contraction(system_file: Path, params, extra: dict, tol: float) -> dict:
    scenario = extra["scenario"]
    spec, _ = load_system_file(system_file)
    x_end = scenario.path.x_start_m + 0.25 * (scenario.path.x_end_m - scenario.path.x_start_m)
    n_wp = 11
    path = scenario.path.model_copy(update={"x_end_m": x_end})
    y0 = scenario.waypoints.start_m
    wp = scenario.waypoints.model_copy(update={"count": n_wp, "end_m": [x_end, y0[1], y0[2]]})
    learn = scenario.learning.model_copy(update={"threshold_N": 1e6})  # Adam off: Eq. 12 alone
    sc = scenario.model_copy(update={"path": path, "waypoints": wp, "learning": learn})
    built = BuiltSystem(spec, Path(system_file), sc, "proposed", 4)
    run = built.run()
    g = sc.path.geometry()
    E = [r.summary.waypoints[:, 1] - g.y(r.summary.waypoints[:, 0]) for r in run.records]
    measured = [float(np.linalg.norm(b) / np.linalg.norm(a)) for a, b in zip(E, E[1:])]
    lam, K = float(params.lambda_), float(params.K_h)
    independent = abs(1 - lam * K)
    lm = pf.lifted_map(
        params.compliant if params.mode == "compliant" else params.tracking,
        params.human(params.human_stiffness_N_per_m),
        lam,
        K,
        (x_end - scenario.path.x_start_m) / (n_wp - 1),
        n_wp,
        scenario.planner.speed_m_per_s,
    )
    # the prediction: Eq. 12 with the arrival forces of the linear robot-human model driven by the planner
    # and the follow-mode human (dampers included), from each measured W_t
    human = params.human(params.human_stiffness_N_per_m)
    robot_m = params.compliant if params.mode == "compliant" else params.tracking
    yd = lambda W: g.y(W[:, 0])  # noqa: E731
    predicted = []
    for rec in run.records[:-1]:
        W = rec.summary.waypoints
        e = W[:, 1] - yd(W)
        try:
            F = pf.arrival_forces(robot_m, human, W, g, sc.planner.speed_m_per_s, spec.system.step_s)
        except ValueError:  # a rigid grip with a hand mass: the static map
            F = -K * e
        predicted.append(float(np.linalg.norm(e + lam * F) / np.linalg.norm(e)))
    rows = []
    for i, m in enumerate(measured):
        row = _row(
            f"ILC contraction, iteration {i + 1} -> {i + 2} (Eq. 12 with the model's arrival forces)",
            predicted[i],
            m,
            tol,
            "the sensor noise and quantisation, and the x-y coupling of Lambda",
        )
        row["static_K_h"] = independent
        rows.append(row)
    return {
        "rows": rows,
        "errors_m": [e.tolist() for e in E],
        "measured": measured,
        "predicted": independent,
        "predicted_lifted": predicted,
        "lifted_spectral_radius": lm["spectral_radius_lifted"],
        "run_error": run.error,
    }


def _fit_damped(t, y):
    """y = c + A e^{-sigma t} cos(w t + phi): (sigma, w)."""
    c0 = float(np.mean(y[-len(y) // 5 :]))
    A0 = float(y[0] - c0)
    # initial guess of w from zero crossings of y - c0
    z = np.nonzero(np.diff(np.sign(y - c0)))[0]
    w0 = math.pi / float(np.mean(np.diff(t[z]))) if z.size > 2 else 10.0
    popt, _ = curve_fit(
        lambda t, c, A, s, w, p: c + A * np.exp(-s * t) * np.cos(w * t + p),
        t,
        y,
        p0=[c0, A0, 5.0, w0, 0.0],
        maxfev=20000,
    )
    return abs(popt[2]), abs(popt[3])


def check_poles(system_file: Path, params, extra: dict, tol: float) -> dict:
    built = extra["built"]
    robot = built.system.components["robot"]
    lam = robot.model.task_mass_matrix(robot.q_start)[:2, :2]
    ev, V = np.linalg.eigh(lam)
    H, u = float(ev[-1]), V[:, -1]
    step = 5.0 * np.array([u[0], u[1], 0.0])
    human_model = built.spec.components["human"].model
    over = {"progression_mode": 0} if Path(human_model).stem in ("msd_human", "msd_human_delayed") else {}
    rec = _bench_run(Path(system_file), {}, human_model, over, step, 1.5)
    t, pos = rec[:, 0], rec[:, 1:3]
    start = pos[0]
    y = (pos - start) @ u
    t_step = 0.05
    mask = t > t_step + 0.12  # the fast mode has decayed
    sigma, wd = _fit_damped(t[mask] - t_step, y[mask])
    wn_m, zeta_m = math.hypot(sigma, wd), sigma / math.hypot(sigma, wd)
    r = mg.RobotImpedance(H, params.compliant.stiffness_N_per_m, params.compliant.damping_Ns_per_m)
    Zn, Zd = params.human(params.human_stiffness_N_per_m).impedance()
    poles = np.roots(np.polyadd(np.polymul([r.mass_kg, r.damping_Ns_per_m, r.stiffness_N_per_m], Zd), Zn))
    cplx = poles[np.abs(poles.imag) > 1e-9]
    dom = cplx[np.argmax(cplx.real)] if cplx.size else poles[np.argmax(poles.real)]
    wn_p, zeta_p = abs(dom), -dom.real / abs(dom)
    from scipy import signal

    den = np.polyadd(np.polymul([r.mass_kg, r.damping_Ns_per_m, r.stiffness_N_per_m], Zd), Zn)
    on = t >= t_step
    y_pred = np.zeros_like(t)
    _, y_pred[on] = signal.step((5.0 * np.asarray(Zd, float), den), T=t[on] - t[on][0])
    why = "the DART arm is not a point mass (Lambda varies with the motion, orientation and posture tasks couple)"
    return {
        "rows": [
            _row("closed-loop dominant natural frequency [rad/s]", wn_p, wn_m, tol, why),
            _row("closed-loop dominant damping ratio", zeta_p, zeta_m, tol, why),
        ],
        "H_e_kg": H,
        "direction": u.tolist(),
        "predicted_poles": [complex(p) for p in poles],
        "fit_sigma": sigma,
        "fit_wd": wd,
        "t": t.tolist()[::10],
        "response_m": y.tolist()[::10],
        "predicted_response_m": y_pred.tolist()[::10],
    }


def _grows(rec: np.ndarray, axis: int, run_s: float) -> bool:
    """Unstable run: it stopped early (diverged), its envelope grows over the last half, or it
    ends in an oscillation as large as its peak (a limit cycle held by the torque limits)."""
    t, y = rec[:, 0], rec[:, 1 + axis]
    if t[-1] < run_s - 0.01 or not np.all(np.isfinite(y)):
        return True
    y = y - np.median(y[-y.size // 4 :])
    n = y.size
    a = np.max(np.abs(y[n // 2 : 3 * n // 4]))
    b = np.max(np.abs(y[3 * n // 4 :]))
    return bool((b > 1.05 * a and b > 1e-6) or b > 0.5 * np.max(np.abs(y)))


def check_delays(
    system_file: Path,
    params,
    extra: dict,
    tol: float,
    run_s: float = 1.5,
    stiff_spring_N_per_m: float = 20000.0,
    bisections: int = 3,
) -> dict:
    rows, runs = [], []
    built = extra["built"]
    robot = built.system.components["robot"]
    # (a) reaction delay of the msd human (follow mode): predicted from max |L| of the location
    h = params.human(params.human_stiffness_N_per_m)
    if not h.rigid:
        reaction = dl.delay_loops("compliant", params.compliant, h, params.sensor())["human_reaction"]
        w = np.logspace(-1, 4, 4000)
        Lmax = float(np.max(np.abs(np.polyval(reaction.Q, 1j * w) / np.polyval(reaction.P, 1j * w))))
        stable_all = []
        for delay in (0.15, 0.5, 1.0):
            rec = _bench_run(
                Path(system_file),
                {},
                "msd_human_delayed",
                {"reaction_delay_s": delay, "progression_mode": 1},
                [5.0, 0.0, 0.0],
                3.0,
            )
            stable_all.append(not _grows(rec, 0, 3.0))
            runs.append({"reaction_delay_s": delay, "stable": stable_all[-1]})
        rows.append(
            {
                "check": f"human reaction delay: stable for every delay (max abs L_reaction = {Lmax:.3g} < 1)"
                if Lmax < 1
                else "human reaction delay",
                "predicted": "stable for every delay" if Lmax < 1 else "finite",
                "measured": f"stable at {[r['reaction_delay_s'] for r in runs if r['stable']]} s",
                "relative_difference": None,
                "agree": bool(Lmax < 1 and all(stable_all)),
                "verdict": "agree" if Lmax < 1 and all(stable_all) else "differ",
            }
        )
    # (b) tracking + stiff spring: sampled-data critical sensor delay vs bisection on delay_s
    # at the path point of zero slope (a spring towards y_d(X_x) couples x into y elsewhere: dy_d/dx up to 2),
    # the mode at sqrt(k / H_e) is along y with x and z free at that frequency: H_e = 1 / (Lambda^-1)_yy
    from ..components.dart_sawyer import DartSawyer

    g = extra["scenario"].path.geometry()
    xs = np.linspace(g.x_start_m, g.x_end_m, 2001)
    slope = np.abs(np.gradient(g.y(xs), xs))
    x0 = float(xs[np.argmin(slope)])
    start = [x0, float(g.y(np.array([x0]))[0]), extra["scenario"].path.plane_z_m]
    probe = DartSawyer(
        "probe", **{**robot.parameters, "start_x_m": start[0], "start_y_m": start[1], "start_z_m": start[2]}
    )
    lam = probe.model.task_mass_matrix(probe.q_start)
    Hy = float(1.0 / np.linalg.inv(lam)[1, 1])
    r = mg.RobotImpedance(Hy, params.compliant.stiffness_N_per_m, params.compliant.damping_Ns_per_m)
    loop = sd.SampledLoop(
        r,
        mg.HumanArm(0.0, 0.0, stiff_spring_N_per_m),
        "tracking",
        params.control_period_s,
        params.sensor_rate_Hz,
        0.0,
        exchange="cosim",
    )
    pred = sd.critical_sensor_delay_fine_s(loop, 0.1)

    def unstable(delay):
        rec = _bench_run(
            Path(system_file),
            {"mode": "tracking"},
            "spring_human",
            {"stiffness_N_per_m": stiff_spring_N_per_m, "target_mode": 0},
            [0.0, 2.0, 0.0],
            run_s,
            {"delay_s": delay, "noise_sigma_N": 0.0},
            track=True,
            start_m=start,
        )
        u = _grows(rec, 1, run_s)
        runs.append({"sensor_delay_s": delay, "unstable": u})
        return u

    if pred is not None:
        # the first unstable delay: upward in steps of pred/8 from pred/2 (stability can switch back at
        # larger delays), then bisection inside the first unstable step
        hi: float | None = None
        lo, lo_ok, hi_ok = 0.5 * pred, False, False
        lo_ok = not unstable(lo)
        d = lo
        while lo_ok and d < 2.0 * pred:
            d += pred / 8.0
            if unstable(d):
                hi, hi_ok = d, True
                break
            lo = d
        hi = hi if hi is not None else 2.0 * pred
        for _ in range(bisections if lo_ok and hi_ok else 0):
            mid = 0.5 * (lo + hi)
            if unstable(mid):
                hi = mid
            else:
                lo = mid
        measured = 0.5 * (lo + hi) if lo_ok and hi_ok else math.nan
        row = _row(
            f"critical F/T delay [s], tracking mode, spring {stiff_spring_N_per_m:g} N/m at x = {x0:.3g} m "
            f"(sampled data, H_e = {Hy:.3g} kg)",
            pred,
            measured,
            max(tol, params.control_period_s / pred, 0.5 * (hi - lo) / pred),
            "more than one control sample apart",
        )
        row["bracket_s"] = [lo, hi]
        row["tolerance"] = (
            f"{100 * tol:g} % or one control sample ({params.control_period_s * 1e3:g} ms, the "
            "resolution of a critical delay stated in samples)"
        )
        if row["agree"] and row["relative_difference"] > tol:
            row["verdict"] = (
                f"agree within one control sample ({(measured - pred) / params.control_period_s:.2f} samples apart)"
            )
        rows.append(row)
    return {"rows": rows, "runs": runs}


def crosscheck_system(system_file, tolerance: float = 0.05, stage: Callable[[str], None] | None = None) -> dict:
    """The predictions of the analysis beside runs of ``system_file``'s components; ``stage`` is called
    with each of :data:`STAGES` as it starts."""
    say = stage or (lambda text: None)
    system_file = Path(system_file)
    say(STAGES[0])
    params, src, extra = system_analysis_params(system_file)
    out: dict[str, Any] = {
        "system_file": str(system_file),
        "tolerance": tolerance,
        "K_h_N_per_m": float(params.K_h),
        "lambda_m_per_N": float(params.lambda_),
    }
    say(STAGES[1])
    out["ilc"] = check_ilc_contraction(system_file, params, extra, tolerance)
    say(STAGES[2])
    out["poles"] = check_poles(system_file, params, extra, tolerance)
    say(STAGES[3])
    out["delays"] = check_delays(system_file, params, extra, tolerance)
    out["rows"] = out["ilc"]["rows"] + out["poles"]["rows"] + out["delays"]["rows"]
    return out


def _f(v):
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    return f"{v:.4g}"


def crosscheck_system_markdown(r: dict) -> str:
    L = [
        f"# {r['system_file']}: analysis predictions beside the co-simulation",
        "",
        f"K_h (system, static) = {r['K_h_N_per_m']:.4g} N/m, lambda = {r['lambda_m_per_N']:g} m/N; tolerance "
        f"{100 * r['tolerance']:g} %.",
        "",
        "| check | predicted | measured (co-simulation) | relative difference | verdict |",
        "|---|---|---|---|---|",
    ]
    for row in r["rows"]:
        rel = row["relative_difference"]
        L.append(
            f"| {row['check']} | {_f(row['predicted'])} | {_f(row['measured'])} | "
            f"{'-' if rel is None else f'{100 * rel:.2f} %'} | {row['verdict']} |"
        )
    L += [
        "",
        f"Static |1 - lambda K_h| = {r['ilc']['predicted']:.4g}; lifted-map spectral radius for the shortened "
        f"path {r['ilc']['lifted_spectral_radius']:.4g}.",
        f"Pole fit: H_e = {r['poles']['H_e_kg']:.4g} kg along {np.round(r['poles']['direction'], 3).tolist()}, "
        f"fitted sigma = {r['poles']['fit_sigma']:.4g} 1/s, omega_d = {r['poles']['fit_wd']:.4g} rad/s "
        "(figure: crosscheck_step.png).",
        "",
        "Delay runs: " + "; ".join(", ".join(f"{k} {v}" for k, v in run.items()) for run in r["delays"]["runs"]),
        "",
    ]
    return "\n".join(L)


def write_crosscheck_system(r: dict, out_dir) -> Path:
    from .margins import _new_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from .report import to_jsonable

    (out / "crosscheck.json").write_text(json.dumps(to_jsonable(r), indent=2) + "\n")
    fig, ax = _new_figure(1, 3, (14.0, 4.0))
    p = r["poles"]
    ax[0, 0].plot(p["t"], np.asarray(p["response_m"]) * 1e3, label="co-simulation (DART + FMU)")
    ax[0, 0].plot(
        p["t"], np.asarray(p["predicted_response_m"]) * 1e3, "r--", label=f"model, H_e = {p['H_e_kg']:.3g} kg"
    )
    ax[0, 0].legend(fontsize=7)
    ax[0, 0].set_xlabel("t [s]")
    ax[0, 0].set_ylabel("displacement along the step [mm]")
    ax[0, 0].set_title("force step: closed interaction loop", fontsize=9)
    ax[0, 0].grid(True, lw=0.3)
    e = r["ilc"]["errors_m"]
    ax[0, 1].semilogy(range(len(e)), [np.linalg.norm(x) for x in e], "o-", label="measured ||E_t||")
    ax[0, 1].semilogy(
        range(len(e)),
        [np.linalg.norm(e[0]) * r["ilc"]["predicted"] ** k for k in range(len(e))],
        "k:",
        label="|1 - lambda K_h|^t (independent waypoints)",
    )
    pl = [np.linalg.norm(e[0])]
    for q in r["ilc"]["predicted_lifted"]:
        pl.append(pl[-1] * q)
    ax[0, 1].semilogy(range(len(pl)), pl, "r--", label="model's arrival forces (dampers, planner)")
    ax[0, 1].set_xlabel("iteration")
    ax[0, 1].legend(fontsize=7)
    ax[0, 1].grid(True, which="both", lw=0.3)
    a = ax[0, 2]
    runs = [x for x in r["delays"]["runs"] if "sensor_delay_s" in x]
    rows = [x for x in r["delays"]["rows"] if "bracket_s" in x]
    if runs:
        a.plot(
            [x["sensor_delay_s"] * 1e3 for x in runs],
            [1 if x["unstable"] else 0 for x in runs],
            "o",
            label="co-simulated runs (1 = unstable)",
        )
    if rows:
        a.axvline(rows[0]["predicted"] * 1e3, color="r", ls="--", label="sampled-data critical delay")
    a.set_xlabel("F/T sensor delay_s [ms]")
    a.set_yticks([0, 1])
    a.set_title("critical delay: tracking mode, stiff spring", fontsize=9)
    a.legend(fontsize=7)
    a.grid(True, lw=0.3)
    fig.tight_layout()
    fig.savefig(out / "crosscheck_step.png", dpi=100)
    path = out / "crosscheck.md"
    path.write_text(crosscheck_system_markdown(r))
    return path
