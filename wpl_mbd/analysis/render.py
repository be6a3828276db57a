"""Rendering of the analysis: report.md and the ILC figures (the numbers come from :func:`.report.analyze`)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from . import convergence as cv
from . import ilc_symbolic as sym
from . import margins as mg


def _fmt(v, unit: str = "", digits: int = 4) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return f"{int(v)}{unit}"
    v = float(v)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}{unit}"


# --------------------------------------------------------------------------------------------
# figures for the ILC part
# --------------------------------------------------------------------------------------------


def plot_convergence(p, Lam, K, rho, dz, nf, path: Path) -> str:
    n = K.shape[0]
    E0 = np.full(n, p.initial_error_m / math.sqrt(n))
    T = int(p.n_iterations)
    clean = cv.simulate_ilc(Lam, K, E0, T)
    dead = cv.simulate_ilc(Lam, K, E0, T, f_tau=p.f_tau)
    noisy = cv.simulate_ilc(
        Lam, K, E0, T, sigma=p.sensor_sigma_N, samples_per_waypoint=p.samples_per_waypoint, rng=p.seed
    )
    fig, ax = mg._new_figure(1, 1, (7.0, 4.5))
    a = ax[0, 0]
    t = np.arange(T + 1)
    floor = 1e-12
    a.semilogy(t, np.maximum(np.linalg.norm(clean, axis=1), floor), label="ILC Eq. 12 (no dead zone, no noise)")
    a.semilogy(t, np.maximum(np.linalg.norm(dead, axis=1), floor), label=f"with dead zone f_tau = {p.f_tau:g} N")
    a.semilogy(t, np.maximum(np.linalg.norm(noisy, axis=1), floor), label=f"with noise sigma = {p.sensor_sigma_N:g} N")
    if rho < 1:
        a.semilogy(t, p.initial_error_m * rho**t, "k:", lw=0.8, label=f"rho^t, rho = {rho:.3g}")
    a.axhline(dz.residual_norm_m, color="r", ls="--", lw=0.8, label="dead-zone band f_tau/K_h")
    if math.isfinite(nf.rms_norm_m) and nf.rms_norm_m > 0:
        a.axhline(nf.rms_norm_m, color="m", ls="--", lw=0.8, label="stationary noise rms")
    a.set_xlabel("iteration t")
    a.set_ylabel("|E_t| [m]")
    a.set_ylim(bottom=max(floor, 1e-6 * p.initial_error_m))
    a.grid(True, which="both", lw=0.3)
    a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path.name


def plot_contraction(p, K, unc, path: Path) -> str:
    w = np.linalg.eigvalsh(K)
    lo, hi = float(w[0]), float(w[-1])
    lam_max = 2.6 / hi
    lams = np.linspace(1e-6, lam_max, 400)
    fig, ax = mg._new_figure(1, 1, (7.0, 4.5))
    a = ax[0, 0]
    nominal = np.maximum(np.abs(1 - lams * lo), np.abs(1 - lams * hi))
    a.plot(lams, nominal, label="nominal K_h: rho(I - lambda K_h)")
    if unc is not None:
        ulo, uhi = cv.eigen_bounds(unc)
        a.plot(
            lams,
            np.maximum(np.abs(1 - lams * ulo), np.abs(1 - lams * uhi)),
            label=f"worst case over the set [{ulo:.3g}, {uhi:.3g}] N/m",
        )
        a.axvline(2 / uhi, color="r", ls="--", lw=0.8, label="robust limit 2/mu_hi")
        a.axvline(2 / (ulo + uhi), color="g", ls=":", lw=0.8, label="optimal 2/(mu_lo+mu_hi)")
    a.axhline(1.0, color="k", lw=0.6)
    if np.ndim(p.lambda_) == 0:
        a.axvline(float(p.lambda_), color="k", ls="-.", lw=0.8, label=f"lambda = {float(p.lambda_):g}")
    a.set_xlabel("scalar learning rate lambda")
    a.set_ylabel("contraction per iteration")
    a.set_ylim(0, 1.6)
    a.grid(True, lw=0.3)
    a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path.name


# --------------------------------------------------------------------------------------------
# markdown
# --------------------------------------------------------------------------------------------


def markdown(p, r: dict, mres: sym.MatrixILCResult, sensor: mg.ForceSensor) -> str:
    L: list[str] = []
    add = L.append
    add("# wpl-mbd model-based analysis\n")
    if not r["converges"]:
        add("## !!! DOES NOT CONVERGE !!!\n")
        add(
            f"**The ILC update W_(t+1) = W_t + lambda F_t diverges for these parameters:** spectral radius "
            f"rho(I - lambda K_h) = **{_fmt(r['contraction_per_iteration'])} >= 1**, so the waypoint error does not "
            f"shrink from one iteration to the next. Admissible range: lambda in "
            f"({_fmt(r['lambda_range'][0])}, {_fmt(r['lambda_range'][1])})"
            f"{' (scale factor on Lambda)' if r['lambda_range_is_scale_factor'] else ''}.\n"
        )
    rob = r.get("robust")
    if rob is not None and not rob["robust_converges"]:
        add("## !!! DOES NOT CONVERGE for every K_h in the uncertainty set !!!\n")
        add(
            f"Worst-case contraction {_fmt(rob['worst_case_contraction'])} >= 1 at K_h = {rob['worst_case_K_h']}; "
            f"robust lambda range ({_fmt(rob['lambda_range'][0])}, {_fmt(rob['lambda_range'][1])}).\n"
        )
    for mode, m in r["margins"].items():
        if not m["closed_loop_stable"]:
            add(f"## !!! INTERACTION LOOP UNSTABLE in {mode} mode !!!\n")
    for w in r["warnings"]:
        if "DELAY MARGIN 0" in w or "UNSTABLE" in w:
            add(f"> **!!! {w}**\n")
    _sampled_data(add, r)
    add("## Summary\n")
    add("| quantity | value |\n|---|---|")
    lk = r["lambda_Kh"]
    add(
        f"| lambda * K_h | {_fmt(lk) if not isinstance(lk, list) else np.array2string(np.array(lk), precision=4, separator=', ').replace(chr(10), '')} |"
    )
    add(f"| converges | {_fmt(r['converges'])} |")
    add(f"| contraction per iteration rho | {_fmt(r['contraction_per_iteration'])} |")
    add(
        f"| lambda range | ({_fmt(r['lambda_range'][0])}, {_fmt(r['lambda_range'][1])})"
        f"{' scale factor on Lambda' if r['lambda_range_is_scale_factor'] else ''} |"
    )
    it = r["iterations_to_error_ratio"]
    add(f"| iterations to {100 * it['error_ratio']:g} % error | {_fmt(it['iterations'])} |")
    dz = r["dead_zone"]
    add(f"| dead-zone residual f_tau/K_h | {_fmt(dz['residual_norm_m'], ' m')} |")
    nf = r["noise_floor"]
    add(f"| noise floor (stationary rms error) | {_fmt(nf['rms_norm_m'], ' m')} |")
    add(f"| mode for margins | {p.mode} |")
    add(f"| gain margin | {_fmt(r['gain_margin_dB'], ' dB')} |")
    add(f"| phase margin | {_fmt(r['phase_margin_deg'], ' deg')} |")
    add(f"| delay margin | {_fmt(r['delay_margin_s'], ' s')} |")
    if rob is not None:
        add(f"| robust lambda range | ({_fmt(rob['lambda_range'][0])}, {_fmt(rob['lambda_range'][1])}) |")
        add(f"| worst-case contraction | {_fmt(rob['worst_case_contraction'])} |")
    add("")
    add(f"{r['message']}\n")
    for w in r["warnings"]:
        add(f"> warning: {w}\n")

    add("## ILC convergence (paper Eq. 12-17)\n")
    add(
        "Error map derived symbolically (CasADi) from W_(t+1) = W_t + Lambda F_t, F_t = K_h (W_tar - W_t): "
        "**E_(t+1) = (I - Lambda K_h) E_t**. Convergence iff rho(I - Lambda K_h) < 1; for scalars "
        "0 < lambda K_h < 2.\n"
    )
    e = r["eq17"]
    add(
        f"* Eq. 17 for scalar K_h, Delta V = K^(K^ - 2) E^T P E: difference to the true Delta V expands to the zero "
        f"polynomial: **{_fmt(e['scalar_identity_holds'])}** (casadi.simplify alone: {_fmt(e['casadi_simplify_alone_gives_zero'])}, "
        f"Hessian test: {_fmt(e['hessian_test_zero'])})."
    )
    add(
        f"* The paper's printed middle line of Eq. 17 is not correct as printed: residual {e['printed_middle_line_residual']}. "
        "The final line is right."
    )
    add(
        "* The step (E - K^E)^T P (E - K^E) = ... = K^(K^ - 2) E^T P E needs K^ scalar, or K^ symmetric and "
        "K^ P = P K^. For symmetric K^ the defect is exactly E^T [K^, P](K^ - I) E. For a matrix K_h or per-axis "
        "Lambda use the discrete Lyapunov equation A^T P A - P = -Q, giving Delta V = -E^T Q E."
    )
    if not e["applies"]:
        add(
            f"* For these parameters K^ = Lambda K_h is a matrix; with P = I the paper's formula is off by up to "
            f"{_fmt(e['paper_formula_residual_P_identity'])} |E|^2."
        )
    if mres.P is not None:
        add(f"* Lyapunov certificate (Q = I): P min eigenvalue {_fmt(mres.P_min_eig)} > 0.")
    add("")
    if rob is not None:
        add("## Robust convergence\n")
        add(f"Uncertainty: {rob['kind']}, stiffness eigenvalues in [{_fmt(rob['mu_lo'])}, {_fmt(rob['mu_hi'])}] N/m.\n")
        add(f"* robust range 0 < lambda < 2/mu_hi = {_fmt(rob['lambda_range'][1])}")
        add(
            f"* worst-case contraction at lambda = {_fmt(rob['lambda'])}: {_fmt(rob['worst_case_contraction'])} "
            f"(nlpsol {_fmt(rob['worst_case_contraction_nlpsol'])}, grid {_fmt(rob['worst_case_contraction_grid'])}, "
            f"closed form {_fmt(rob['worst_case_contraction_closed_form'])})"
        )
        add(
            f"* optimal lambda 2/(mu_lo + mu_hi) = {_fmt(rob['optimal_lambda'])} with contraction "
            f"{_fmt(rob['optimal_contraction'])}"
        )
        add(f"* worst-case iterations to {100 * p.error_ratio:g} %: {_fmt(rob['iterations_worst_case'])}\n")
    add("## Effects outside the proof\n")
    add(
        f"**Dead zone.** The paper's ILC (Eq. 12) uses all forces and converges to E = 0 (noise-free). If an update "
        f"is gated by ||F|| > f_tau (as the Adam step is, Eq. 6), it stops inside ||E|| <= f_tau/sigma_min(K_h) = "
        f"**{_fmt(dz['residual_norm_m'], ' m')}** (per axis {np.array2string(np.asarray(dz['residual_band_m']), precision=4)} m); "
        f"from {_fmt(dz['initial_error_m'], ' m')} it enters the band after {_fmt(dz['iterations_to_enter_band_from_initial_error'])} iterations.\n"
    )
    add(
        f"**Sensor noise.** With white force noise sigma = {_fmt(nf['sigma_N'], ' N')} averaged over M = "
        f"{nf['samples_per_waypoint']} samples per waypoint, the error settles to a stationary spread: variance "
        f"lambda sigma^2/(M K (2 - lambda K)) (scalar) or the discrete Lyapunov solution; std per axis "
        f"{np.array2string(np.asarray(nf['stationary_std_m']), precision=4)} m, interaction-force std "
        f"{np.array2string(np.asarray(nf['force_std_N']), precision=4)} N.\n"
    )
    add("## Interaction-loop margins (inside one iteration)\n")
    add(
        "Per axis: robot admittance Y(s) = 1/(H_e s^2 + K_v s + K_p) (Eq. 3), human arm Z_h(s) = m_h s^2 + d_h s + k_h "
        "(rigid grip; an msd human FMU's hand on its contact C = d_c s + k_c: Z_h = C (m_h s^2 + d_h s + k_h) / "
        "(m_h s^2 + d_h s + k_h + C)), "
        f"F/T sensor S(s) = Pade_{p.pade_order}(exp(-s tau)), tau = transport delay + half sample "
        f"= {_fmt(sensor.effective_delay_s * 1e3, ' ms')}.\n"
    )
    add(
        "* compliant: the controller does not cancel F_h; the human acts mechanically, the sensor is not in the "
        "physical loop: L = Y Z_h"
        + (" (here with the measured force in the loop: L = Y Z_h S)" if p.compliant_uses_measured_force else "")
        + "."
    )
    add(
        "* tracking (Eq. 3): the measured F_h is cancelled, the robot sees the physical minus the delayed measured "
        "force: L = Y (1 - S) Z_h.\n"
    )
    add(
        "| mode | K_p [N/m] | K_v [N s/m] | H_e [kg] | GM [dB] | PM [deg] | DM [s] | min abs(1+L) | stable | "
        f"critical sensor delay [s] | critical delay, k_h = {p.stiff_arm_N_per_m:g} N/m [s] | critical k_h [N/m] |"
    )
    add("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for mode, m in r["margins"].items():
        rb = m["robot"]
        add(
            f"| {mode} | {_fmt(rb['stiffness_N_per_m'])} | {_fmt(rb['damping_Ns_per_m'])} | {_fmt(rb['mass_kg'])} | "
            f"{_fmt(m['gain_margin_dB'])} | {_fmt(m['phase_margin_deg'])} | {_fmt(m['delay_margin_s'])} | "
            f"{_fmt(m['stability_margin'])} | {_fmt(m['closed_loop_stable'])} | {_fmt(m['critical_sensor_delay_s'])} | "
            f"{_fmt(m['critical_sensor_delay_stiff_arm_s'])} | "
            f"{_fmt(m['critical_human_stiffness_N_per_m'])} |"
        )
    add("")
    add(
        "Conventions (python-control's): PM = 180 deg + arg L at the gain crossover, in (-180, 180] deg, the "
        "crossover of smallest |PM| reported; GM at the phase crossover closest to |L| = 1; DM = the smallest extra "
        "delay that destabilises: 0 when |L(j inf)| >= 1 (a delayed biproper loop is of neutral type), else the "
        "smallest T_i = lag_i / w_i over the *falling* crossovers (where the crossing root enters the right half "
        'plane). inf = no such crossover. In analysis.json infinite values are the string "inf".\n'
    )
    for mode, m in r["margins"].items():
        add(
            f"**{mode}**: |L(j inf)| = {_fmt(m['L_inf'])}; Nyquist frequency of the sampled signal in the loop "
            f"{_fmt(m['nyquist_rad_s'], ' rad/s')}.\n"
        )
        if m["crossovers"]:
            add(
                "| crossover [rad/s] | direction | PM [deg] | root on the axis at delay [s] | destabilising | above Nyquist |"
            )
            add("|---|---|---|---|---|---|")
            for c in m["crossovers"]:
                add(
                    f"| {_fmt(c['frequency_rad_s'])} | {c['direction']} | {_fmt(c['phase_margin_deg'])} | "
                    f"{_fmt(c['delay_margin_s'])} | {_fmt(c['destabilising'])} | "
                    f"{'**yes: not valid for the sampled loop**' if c['above_nyquist'] else 'no'} |"
                )
            add("")
        if m.get("warning"):
            add(f"> {m['warning']}\n")
        add(
            f"Each delay where it acts ({mode} mode, continuous time; the sampled-data section above is the "
            "model as it runs):\n"
        )
        add("| delay location | where it acts | abs(L(j inf)) | PM [deg] | DM [s] | note |")
        add("|---|---|---|---|---|---|")
        for name, d in m["delays"].items():
            add(
                f"| {name} | {d['where']} | {_fmt(d['L_inf'])} | {_fmt(d['phase_margin_deg'])} | "
                f"**{_fmt(d['delay_margin_s'])}** | {(d['warning'] or '').replace('|', 'abs ')} |"
            )
        add("")
        if "delay_margin_over_H_e_s" in m:
            add(
                "Delay margins [s] at the ends of the DART Sawyer's H_e range: "
                + "; ".join(
                    f"H_e = {H} kg: " + ", ".join(f"{n} {_fmt(v)}" for n, v in dd.items())
                    for H, dd in m["delay_margin_over_H_e_s"].items()
                )
                + "\n"
            )
    _proof(add, r, p)
    _provenance(add, r)
    add("## Figures\n")
    for f in r["figures"]:
        add(f"![{f}]({f})")
    add("")
    add("## Parameters and assumptions\n")
    add(
        "From the paper (Table I): lambda = 0.015, K_h = 10 N/m, f_tau = 1 N (defaults). Engineering values "
        "(not from the paper): sensor noise, rate and delay, robot effective mass and impedance per mode, human arm "
        "mass/damping, initial error.\n"
    )
    add("```")
    for f in dataclasses.fields(p):
        add(f"{f.name} = {getattr(p, f.name)!r}")
    add("```\n")
    return "\n".join(L)


def _sampled_data(add, r: dict) -> None:
    sdm = r["sampled_data"]
    add("## Sampled-data model (as the loop runs)\n")
    add(
        f"{sdm['model']}. Spectral radius per control step (< 1: stable), gain margins as the factor on the "
        "delayed path at which it reaches 1, critical delays as the first whole number of samples that "
        "destabilises.\n"
    )
    add(
        "| mode | spectral radius / step | stable | GM impedance force | critical robot-force delay [samples] (s) | "
        "GM measured force | critical sensor delay [samples] (s) |"
    )
    add("|---|---|---|---|---|---|---|")
    for mode in ("compliant", "tracking"):
        m = sdm.get(mode)
        if not m:
            continue
        crit_r = m["critical_robot_delay_samples"]
        crit_s = m.get("critical_sensor_delay_samples")
        robot_d = "none up to 300" if crit_r is None else f"{crit_r} ({_fmt(m['critical_robot_delay_s'])})"
        if not m["sensor_in_loop"]:
            gm_s, sens_d = "sensor not in the loop", "-"
        else:
            gm_s = _fmt(m.get("measured_gain_margin"))
            sens_d = "none up to 100" if crit_s is None else f"{crit_s} ({_fmt(m['critical_sensor_delay_s'])})"
        add(
            f"| {mode} | {_fmt(m['spectral_radius_per_step'], digits=6)} | {'yes' if m['stable'] else '**NO**'} | "
            f"{_fmt(m['impedance_gain_margin'])} | {robot_d} | {gm_s} | {sens_d} |"
        )
    add("")
    add(
        "Discrete-time margins of the loop broken where it runs at one rate (L(e^(j w T)), python-control's "
        "convention: PM = (angle L mod 360) - 180 deg at |L| = 1, every crossover below the Nyquist frequency "
        "pi/T of that rate; delay margin in samples of that rate, from the crossovers where |L| falls):\n"
    )
    add(
        "| mode | broken at | T [s] | Nyquist [rad/s] | PM [deg] | crossover [rad/s] | GM (phase crossover "
        "[rad/s]) | delay margin [samples] (s) | all crossovers (w, direction, PM) |"
    )
    add("|---|---|---|---|---|---|---|---|---|")
    for mode in ("compliant", "tracking"):
        m = sdm.get(mode)
        if not m or "discrete_margins" not in m:
            continue
        d = m["discrete_margins"]
        cr = (
            "; ".join(f"{_fmt(c['w_rad_s'])} {c['direction']} {_fmt(c['phase_margin_deg'])}" for c in d["crossovers"])
            or "no gain crossover below Nyquist"
        )
        add(
            f"| {mode} | {d['broken_at']} | {_fmt(d['dt_s'])} | {_fmt(d['nyquist_rad_s'])} | "
            f"{_fmt(d['phase_margin_deg'])} | {_fmt(d['crossover_rad_s'])} | {_fmt(d['gain_margin'])} "
            f"({_fmt(d['phase_crossover_rad_s'])}) | {_fmt(d['delay_margin_samples'])} ({_fmt(d['delay_margin_s'])}) | "
            f"{cr} |"
        )
    add("")


def _proof(add, r: dict, p) -> None:
    pr = r["proof"]
    add("## The proof beyond the scalar case\n")
    tg = pr["transient_growth"]
    add(
        f"* **Transient growth**: sup_t ||(I - Lambda K_h)^t||_2 = {_fmt(tg['sup_norm'])} (at t = "
        f"{tg['sup_at_iteration']}); ||A^t||_2 <= {tg['error_ratio']:g} for every t >= "
        f"{_fmt(tg['iterations_to_ratio_2norm'])} (the spectral radius {_fmt(tg['spectral_radius'])} alone gives "
        f"{_fmt(tg['iterations_to_ratio_from_rho'])}); bound from the Lambda^-1 norm: sqrt(cond Lambda) rho^t = "
        f"{_fmt(tg['P_norm_bound_factor'])} rho^t."
    )
    c = pr["inverse_lambda_certificate"]
    add(
        f"* **Monotone convergence in ||E||_P, P = Lambda^-1**: A^T Lambda^-1 A - Lambda^-1 = -K^(1/2)(2I - "
        f"K^(1/2) Lambda K^(1/2)) K^(1/2); identity residual {_fmt(c['identity_residual'])} (scale "
        f"{_fmt(c['scale'])}); largest eigenvalue of the left side {_fmt(c['lhs_max_eig'])}; eig(Lambda K_h) = "
        f"{np.array2string(np.asarray(c['lambda_K_eigenvalues']), precision=4)}; certifies (all in (0, 2)): "
        f"**{_fmt(c['certifies'])}**; contraction per iteration in that norm {_fmt(c['P_norm_contraction'])}."
    )
    if "common_lyapunov" in pr:
        cl = pr["common_lyapunov"]
        add(
            f"* **K_h varying within the set** ({cl['samples']} samples/vertices): common Lyapunov function "
            f"V = E^T Lambda^-1 E holds iff eig(Lambda^(1/2) K Lambda^(1/2)) in (0, 2) over the set: range "
            f"[{_fmt(cl['min_eig_Lambda_K_over_set'])}, {_fmt(cl['max_eig_Lambda_K_over_set'])}] -> "
            f"**{'converges for any sequence in the set' if cl['common_lyapunov'] else 'NOT certified (the set reaches lambda K >= 2)'}**"
            f" (worst contraction {_fmt(cl['worst_P_norm_contraction'])})."
        )
    if "common_lyapunov_lmi" in pr:
        lm = pr["common_lyapunov_lmi"]
        cl = pr["common_lyapunov"]
        add(
            f"* **K_h varying within the set, LMI** (CasADi/ipopt, {lm['vertices']} {lm['vertex_kind']}): common P "
            f"with A_i^T P A_i <= gamma^2 P for every vertex A_i = I - Lambda K_i: **{lm['verdict']}**; decay rate "
            f"certified gamma = {_fmt(lm['decay_rate'])} per iteration in ||E||_P (Lambda^-1 certificate: "
            f"{_fmt(cl['worst_P_norm_contraction'])}; lower bound max_i rho(A_i) = {_fmt(lm['decay_lower_bound'])}); "
            f"checked with numpy: max eig(A_i^T P A_i - P) = {_fmt(lm['max_eig_ATPA_minus_P'])}, min eig P = "
            f"{_fmt(lm['P_min_eig'])}; P = {np.array2string(np.asarray(lm['P']), precision=4)}."
        )
    if "lifted_map" in pr:
        lm = pr["lifted_map"]
        add(
            f"* **Waypoints coupled through the planned path** (constant-speed planner, {lm['n_waypoints']} "
            f"waypoints, {_fmt(lm['segment_time_s'], ' s')} per segment): rho(I - lambda K_h G) = "
            f"{_fmt(lm['spectral_radius_lifted'])} beside {_fmt(lm['spectral_radius_independent'])} for independent "
            f"waypoints; ||I - lambda K_h G||_2 = {_fmt(lm['norm_lifted'])}; G diagonal >= {_fmt(lm['G_diagonal_min'])}, "
            f"off-diagonal <= {_fmt(lm['G_offdiagonal_max'])}."
        )
    if "adam" in pr:
        ad = pr["adam"]
        add(
            f"* **Adam step** (Algorithm 1): one update moves a waypoint at most {_fmt(ad['per_update_m'], ' m')} "
            f"(alpha (1 - beta1)/sqrt(1 - beta2), Kingma & Ba), at most {_fmt(ad['per_waypoint_per_iteration_m'], ' m')} "
            f"per waypoint and iteration ({p.max_replans_per_segment} re-plans); with the ILC contracting at "
            f"{_fmt(ad['ilc_contraction'])}: ||E_t|| <= rho^t ||E_0|| + B/(1 - rho), bounded: "
            f"**{_fmt(ad['bounded'])}** (B/(1 - rho) = {_fmt(ad['ultimate_bound_m'], ' m')}, a worst-case bound)."
        )
    for mode, ps in pr["passivity"].items():
        bands = ", ".join(f"{_fmt(a)}-{_fmt(b)}" for a, b in ps["negative_bands_rad_s"][:6])
        add(
            f"* **Passivity, {mode}** (admittance the human feels, V/F_h, exact sensor delay and hold): "
            + (
                "passive at every frequency."
                if ps["passive"]
                else f"**NOT passive**: Re < 0 in {bands} rad/s (min {_fmt(ps['min_real_part'])} at "
                f"{_fmt(ps['w_at_min_rad_s'])} rad/s): stability with one human model does not cover every human."
            )
        )
    rows = pr["human_mass_damping"]
    add("\nDelay margins [s] over human mass and damping (k_h as above):\n")
    modes = [k for k in rows[0] if k not in ("human_mass_kg", "human_damping_Ns_per_m")]
    locs = {m: [k for k in rows[0][m] if k != "stable"] for m in modes}
    add("| m_h [kg] | d_h [N s/m] | " + " | ".join(f"{m}: {loc}" for m in modes for loc in locs[m]) + " |")
    add("|---|---|" + "---|" * sum(len(v) for v in locs.values()))
    for row in rows:
        add(
            f"| {row['human_mass_kg']:g} | {row['human_damping_Ns_per_m']:g} | "
            + " | ".join(_fmt(row[m][loc]) for m in modes for loc in locs[m])
            + " |"
        )
    add("")


def _provenance(add, r: dict) -> None:
    if not r.get("provenance"):
        return
    add("## Where each value came from\n")
    add("| value | source |\n|---|---|")
    for k, v in sorted(r["provenance"].items()):
        add(f"| {k} | {v} |")
    add("")
