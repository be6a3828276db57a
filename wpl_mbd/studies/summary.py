"""A study's summary: per-case table, figures against each varied key, the analysis over the map.

Prediction (Eq. 15): the waypoint error contracts by rho = |1 - lambda K_h| per iteration, so
from the first iteration's mean path error e_1 the tolerance is reached at iteration
1 + ceil(log(tol / e_1) / log(rho)) when rho < 1, and never when rho >= 1. A case disagrees
when that prediction (within the iterations run) and the measured convergence differ.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..learning.ilc import ilc_contraction
from ..runs.atomic import replacing, write_text
from .cases import Study
from .dataset import Dataset

CRITERIA = ("force_function_zero", "mean_path_error")


def case_rows(study: Study, out: Path) -> list[dict]:
    """One dict per finished case: its columns plus ``rows`` (its iterations, in order)."""
    table = Dataset(out, study).read()  # a damaged case file is moved aside and left out (its one line)
    by_case: dict[str, dict] = {}
    for row in table.to_pylist():
        case = by_case.setdefault(row["case_id"], {k: v for k, v in row.items()} | {"rows": []})
        if row["iteration"] is not None:
            case["rows"].append(row)
    for c in by_case.values():
        c["rows"].sort(key=lambda r: r["iteration"])
        last = c["rows"][-1] if c["rows"] else {}
        for m in study.spec.study.metrics:
            c[f"final_{m}"] = last.get(m)
        c["iterations_run"] = len(c["rows"])
    return [by_case[k] for k in sorted(by_case)]


def predicted_converged_at(rho: float | None, e1: float | None, tol: float | None) -> int | None:
    """Iteration at which e_1 rho^(t-1) <= tol (None: never, or no prediction)."""
    if rho is None or e1 is None or tol is None:
        return None
    if e1 <= tol:
        return 1
    if rho >= 1.0:
        return None
    if rho == 0.0:
        return 2
    return 1 + math.ceil(math.log(tol / e1) / math.log(rho))


def prediction_rows(study: Study, cases: list[dict]) -> list[dict]:
    """Cases with a prediction: predicted and measured convergence, and whether they agree."""
    from ..evaluation.metrics import iterations_to_converge
    from .case_run import loop_stiffness

    crit = study.spec.analysis.criterion
    loop = study.spec.analysis.stiffness_model == "loop"
    content = {c["case_id"]: c["content"] for c in study.cases}
    out = []
    for c in cases:
        if c.get("analysis_rho") is None or c["status"] != "ok":
            continue
        if loop:  # the stiffness the ILC sees, from the case's system
            k = loop_stiffness(content[c["case_id"]], str(study.file), c["analysis_stiffness_N_per_m"])
            c = {**c, "analysis_stiffness_N_per_m": k, "analysis_rho": ilc_contraction(c["analysis_lambda_m_per_N"], k)}
        e = [r.get("mean_path_error_m") for r in c["rows"]]
        e1 = e[0] if e and e[0] is not None else None
        study_tol = study.spec.analysis.path_error_tolerance_m  # > 0 when given
        tol = study_tol if study_tol is not None else c.get("path_error_tolerance_m")
        if study_tol is not None and crit == "mean_path_error" and None not in e:
            c = {**c, "converged_at_mean_path_error": iterations_to_converge(c["rows"], crit, study_tol)}
        pred = predicted_converged_at(c["analysis_rho"], e1, tol)
        n = c["iterations_run"]
        predicted = pred is not None and pred <= n
        measured = c.get(f"converged_at_{crit}") is not None
        ratio = None
        if len(e) >= 2 and e1 and e[-1] is not None and e1 > 0:
            ratio = (e[-1] / e1) ** (1.0 / (len(e) - 1))
        out.append(
            {
                **c,
                "predicted_converged_at": pred,
                "predicted_converges": predicted,
                "measured_converges": measured,
                "measured_ratio": ratio,
                "agrees": predicted == measured,
            }
        )
    return out


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _factor_keys(study: Study) -> list[str]:
    return [k for f in study.factors for k in f.keys]


def _group_key(c: dict, keys: list[str]) -> tuple:
    return tuple(c.get(k) for k in keys)


def markdown(study: Study, cases: list[dict], figures: list[str]) -> str:
    keys = _factor_keys(study)
    metrics = study.spec.study.metrics
    failed = [c for c in cases if c["status"] != "ok"]
    lines = [
        f"# Study {study.name}",
        "",
        study.spec.study.description,
        "",
        f"{len(cases)} of {len(study.cases)} cases finished, {len(failed)} failed. Base system: "
        f"`{study.system_file.name}`; fingerprint {study.fingerprint}.",
        "",
    ]
    if figures:
        lines += ["Figures: " + ", ".join(f"`{f}`" for f in figures), ""]
    if study.spec.summary.compare:
        lines += compare_table(study, cases) + [""]
    preds = prediction_rows(study, cases)
    if preds:
        crit = study.spec.analysis.criterion
        bad = [p for p in preds if not p["agrees"]]
        lines += [
            "## Analysis against measurement",
            "",
            f"Prediction: rho = |1 - lambda K_h| (Eq. 15) from `{study.spec.analysis.learning_rate_key}` and "
            f"`{study.spec.analysis.stiffness_key}`"
            + (
                " as the loop stiffness (K_h, hand contact and compliant robot in series)"
                if study.spec.analysis.stiffness_model == "loop"
                else ""
            )
            + "; converges within the iterations run if "
            f"e_1 rho^(t-1) <= tol for some t <= N. Measured: converged under `{crit}`"
            + (
                f" (tolerance {study.spec.analysis.path_error_tolerance_m:g} m)"
                if study.spec.analysis.path_error_tolerance_m
                else ""
            )
            + ".",
            "",
            f"{len(preds) - len(bad)} of {len(preds)} cases agree; {len(bad)} disagree.",
            "",
        ]
        if study.spec.analysis.stiffness_interval_N_per_m:
            lo, hi = study.spec.analysis.stiffness_interval_N_per_m
            lines += [f"Robust limit for K_h in [{lo:g}, {hi:g}] N/m: 0 < lambda < 2 / {hi:g} = {2 / hi:.4g} m/N.", ""]
        if bad:
            lines += [
                "### Cases where prediction and measurement disagree",
                "",
                "| case | " + " | ".join(keys) + " | lambda K_h | rho | predicted at | measured at | "
                "measured ratio/iter |",
                "|" + "---|" * (len(keys) + 6),
            ]
            for p in bad:
                lk = p["analysis_lambda_m_per_N"] * p["analysis_stiffness_N_per_m"]
                lines.append(
                    f"| {p['case_id']} | "
                    + " | ".join(_fmt(p.get(k)) for k in keys)
                    + f" | {lk:.3g} | {p['analysis_rho']:.3g} | {_fmt(p['predicted_converged_at'])} | "
                    f"{_fmt(p.get(f'converged_at_{crit}'))} | {_fmt(p['measured_ratio'])} |"
                )
            lines.append("")
    lines += [
        "## Cases",
        "",
        "| case | "
        + " | ".join(keys)
        + " | rep | converged (eps_t = 0) | converged (path error) | "
        + " | ".join(f"final {m}" for m in metrics)
        + " | error |",
        "|" + "---|" * (len(keys) + 5 + len(metrics)),
    ]
    for c in cases:
        lines.append(
            f"| {c['case_id']} | "
            + " | ".join(_fmt(c.get(k)) for k in keys)
            + f" | {c['repetition']} | {_fmt(c['converged_at_force_function_zero'])} | "
            f"{_fmt(c['converged_at_mean_path_error'])} | "
            + " | ".join(_fmt(c.get(f"final_{m}")) for m in metrics)
            + f" | {(c['error'] or '').replace('|', '/')[:160]} |"
        )
    return "\n".join(lines) + "\n"


def compare_table(study: Study, cases: list[dict]) -> list[str]:
    """Iterations to converge (eps_t = 0 / path error) per value of ``summary.compare``, per combination of the rest."""
    cmp = study.spec.summary.compare
    target = study.spec.summary.target or {}
    others = [k for k in _factor_keys(study) if k != cmp]
    cols = []
    for c in cases:
        if c.get(cmp) not in cols:
            cols.append(c.get(cmp))
    groups: dict[tuple, dict] = defaultdict(dict)
    for c in cases:
        groups[_group_key(c, others)][c.get(cmp)] = c
    lines = [f"## Iterations to converge per `{cmp}` (eps_t = 0 / mean path error)", ""]
    if target:
        hits = {
            crit: [
                g
                for g, row in groups.items()
                if all(row.get(v, {}).get(f"converged_at_{crit}") == n for v, n in target.items())
            ]
            for crit in CRITERIA
        }
        order = [v for v, _ in sorted(target.items(), key=lambda kv: kv[1])]
        strict = {crit: [g for g, row in groups.items() if _ordered(row, order, crit)] for crit in CRITERIA}
        want = ", ".join(f"{v} = {n}" for v, n in target.items())
        for crit in CRITERIA:
            lines.append(
                f"- `{crit}`: {len(hits[crit])} of {len(groups)} combinations give exactly {want}; "
                f"{len(strict[crit])} give the order {' < '.join(order)} (all converged)."
            )
        lines.append("")
    lines += [
        "| " + " | ".join(others) + " | " + " | ".join(str(v) for v in cols) + " |",
        "|" + "---|" * (len(others) + len(cols)),
    ]
    for g, row in groups.items():
        cells = []
        for v in cols:
            case = row.get(v)
            cells.append(
                "-"
                if case is None
                else f"{_fmt(case['converged_at_force_function_zero'])} / {_fmt(case['converged_at_mean_path_error'])}"
            )
        lines.append("| " + " | ".join(_fmt(x) for x in g) + " | " + " | ".join(cells) + " |")
    return lines


def _ordered(row: dict, order: list, crit: str) -> bool:
    vals = [row.get(v, {}).get(f"converged_at_{crit}") for v in order]
    return all(v is not None for v in vals) and all(a < b for a, b in zip(vals, vals[1:]))


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def figure_per_key(study: Study, cases: list[dict], key: str, path: Path) -> Path:
    """Iterations to converge (both criteria), final path error and final force against ``key``."""
    from matplotlib.figure import Figure

    metrics = study.spec.study.metrics
    panels = [
        ("converged_at_force_function_zero", "iterations to converge (eps_t = 0)"),
        ("converged_at_mean_path_error", "iterations to converge (path error)"),
    ]
    panels += [
        (f"final_{m}", f"final {m}") for m in ("mean_path_error_m", "max_force_N", "mean_force_N") if m in metrics
    ]
    ok = [c for c in cases if c["status"] == "ok"]
    xs_raw: list = [c.get(key) for c in ok]  # numbers (``numeric``) or categories
    numeric = _numeric(xs_raw)
    cats = sorted({str(x) for x in xs_raw}) if not numeric else []
    fig = Figure(figsize=(3.4 * len(panels), 3.2))
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    n_it = max((c["iterations_run"] for c in ok), default=1)
    for ax, (col, title) in zip(axes, panels):
        xs, ys, never = [], [], []
        for c, x in zip(ok, xs_raw):
            xv = float(x) if numeric else cats.index(str(x))
            v = c.get(col)
            if v is None and col.startswith("converged_at"):
                never.append(xv)
            elif v is not None:
                xs.append(xv)
                ys.append(float(v))
        ax.plot(xs, ys, "o", alpha=0.6, ms=4)
        if never:
            ax.plot(never, [n_it + 1] * len(never), "x", color="C3", label="not converged")
            ax.legend(fontsize=7)
        if xs:  # the mean over the other factors
            ux = sorted(set(xs))
            means = [np.mean([y for x, y in zip(xs, ys) if x == u]) for u in ux]
            ax.plot(ux, means, "-" if numeric else "_", color="k", lw=1, ms=14, label="mean")
        if not numeric:
            ax.set_xticks(range(len(cats)), cats, rotation=30, fontsize=7)
        elif len(set(xs)) > 2 and min(xs) > 0 and max(xs) / min(xs) > 20:
            ax.set_xscale("log")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(key, fontsize=8)
        ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.06, right=0.99, top=0.88, bottom=0.25, wspace=0.35)
    _save(fig, path, dpi=110)
    return path


def figure_analysis_map(study: Study, preds: list[dict], path: Path) -> Path:
    """Measured convergence over (K_h, lambda) with the predicted boundary lambda K_h = 2 and rho contours."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    ax, ax2 = fig.subplots(1, 2)
    k = np.array([p["analysis_stiffness_N_per_m"] for p in preds])
    lam = np.array([p["analysis_lambda_m_per_N"] for p in preds])
    kk = np.geomspace(k.min() / 1.5, k.max() * 1.5, 200)
    ll = np.geomspace(lam.min() / 1.5, lam.max() * 1.5, 200)
    K, L = np.meshgrid(kk, ll)
    rho = np.abs(1 - L * K)
    cs = ax.contour(K, L, rho, levels=[0.25, 0.5, 0.75, 0.9], colors="0.6", linewidths=0.8)
    ax.clabel(cs, fontsize=7, fmt="rho=%.2g")
    ax.plot(kk, 2 / kk, "k-", lw=1.5, label="predicted boundary lambda K_h = 2 (rho = 1)")
    ax.plot(kk, 1 / kk, "k:", lw=1, label="lambda K_h = 1 (rho = 0)")
    if study.spec.analysis.stiffness_interval_N_per_m:
        hi = study.spec.analysis.stiffness_interval_N_per_m[1]
        ax.axhline(2 / hi, color="C2", ls="--", lw=1, label=f"robust limit 2 / {hi:g}")
    conv = np.array([p["measured_converges"] for p in preds])
    agree = np.array([p["agrees"] for p in preds])
    ax.scatter(k[conv], lam[conv], c="C0", marker="o", label="measured: converged", zorder=3)
    ax.scatter(k[~conv], lam[~conv], c="C3", marker="x", label="measured: not converged", zorder=3)
    if (~agree).any():
        ax.scatter(k[~agree], lam[~agree], s=140, facecolors="none", edgecolors="k", label="disagrees", zorder=4)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("K_h (N/m)" if study.spec.analysis.stiffness_model == "human" else "loop stiffness K (N/m)")
    ax.set_ylabel("lambda (m/N)")
    ax.set_title(f"convergence ({study.spec.analysis.criterion}) over the predicted map", fontsize=9)
    ax.legend(fontsize=6, loc="lower left")
    r = [(p["analysis_rho"], p["measured_ratio"]) for p in preds if p["measured_ratio"] is not None]
    if r:
        x, y = zip(*r)
        ax2.plot(x, y, "o", alpha=0.7)
        top = max(max(x), max(y), 1.1)
        ax2.plot([0, top], [0, top], "k:", lw=1, label="measured = predicted")
        ax2.axhline(1, color="C3", lw=0.8)
        ax2.axvline(1, color="C3", lw=0.8)
        ax2.legend(fontsize=7)
    ax2.set_xlabel("predicted contraction rho = |1 - lambda K_h|")
    ax2.set_ylabel("measured (e_N / e_1)^(1/(N-1)), mean path error")
    ax2.set_title("contraction per iteration", fontsize=9)
    ax2.grid(alpha=0.3)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.13, wspace=0.28)
    _save(fig, path, dpi=110)
    return path


def figure_repetitions(study: Study, cases: list[dict], path: Path) -> Path:
    """Per iteration, mean and min-max band across repetitions of each combination (Fig. 9 a-c)."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    keys = _factor_keys(study)
    label_cols = ["label:" + ",".join(f.keys) for f in study.factors if f.labels is not None]
    metrics: list[str] = [
        m for m in ("mean_path_error_m", "max_force_N", "force_function") if m in study.spec.study.metrics
    ]
    metrics = metrics or list(study.spec.study.metrics[:3])
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for c in cases:
        if c["rows"]:
            groups[_group_key(c, keys)].append(c)
    fig = Figure(figsize=(3.7 * len(metrics), 3.3))
    axes = np.atleast_1d(fig.subplots(1, len(metrics)))
    for gi, (g, members) in enumerate(groups.items()):
        first = members[0]
        label = ", ".join(str(first.get(c)) for c in label_cols) or ", ".join(f"{k}={_fmt(v)}" for k, v in zip(keys, g))
        for ax, m in zip(axes, metrics):
            its = sorted({r["iteration"] for c in members for r in c["rows"]})
            vals = [[r[m] for c in members for r in c["rows"] if r["iteration"] == i and r[m] is not None] for i in its]
            mean = [np.mean(v) for v in vals]
            ax.plot(its, mean, "o-", color=f"C{gi}", label=f"{label} (n = {len(members)})")
            ax.fill_between(its, [min(v) for v in vals], [max(v) for v in vals], color=f"C{gi}", alpha=0.2)
    for ax, m in zip(axes, metrics):
        ax.set_title(f"{m}: mean, min-max band", fontsize=9)
        ax.set_xlabel("iteration")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    if "mean_path_error_m" in metrics:
        tol = next((c.get("path_error_tolerance_m") for c in cases if c.get("path_error_tolerance_m")), None)
        if tol:
            axes[metrics.index("mean_path_error_m")].axhline(tol, color="k", ls=":", lw=1)
    axes[0].legend(fontsize=7)
    fig.subplots_adjust(left=0.06, right=0.99, top=0.88, bottom=0.16, wspace=0.3)
    _save(fig, path, dpi=120)
    return path


def _save(fig, path: Path, dpi: int) -> None:
    """The figure as ``path``, replaced atomically (an interrupt never leaves half a PNG)."""
    with replacing(path, suffix=path.suffix) as tmp:
        fig.savefig(tmp, dpi=dpi)


def write_summary(study: Study, out: str | Path) -> Path:
    """summary.md and the figures of the study's dataset in ``out``; returns the summary's path."""
    out = Path(out)
    Dataset(out, study).check_recorded(required=True)  # this study's folder (one line otherwise)
    cases = case_rows(study, out)
    figs: list[str] = []
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    if cases:
        for f in study.factors:
            for key in f.keys:
                if len({str(c.get(key)) for c in cases}) > 1:
                    name = "vs-" + key.replace(".", "_").replace(":", "_") + ".png"
                    figure_per_key(study, cases, key, fig_dir / name)
                    figs.append(f"figures/{name}")
        preds = prediction_rows(study, cases)
        if preds and len({(p["analysis_lambda_m_per_N"], p["analysis_stiffness_N_per_m"]) for p in preds}) > 1:
            figure_analysis_map(study, preds, fig_dir / "analysis-map.png")
            figs.append("figures/analysis-map.png")
            with_lk = [
                {**p, "lambda K (analysis)": p["analysis_lambda_m_per_N"] * p["analysis_stiffness_N_per_m"]}
                for p in preds
            ]
            figure_per_key(study, with_lk, "lambda K (analysis)", fig_dir / "vs-lambda_K.png")
            figs.append("figures/vs-lambda_K.png")
        if study.spec.repetitions.count > 1:
            figure_repetitions(study, cases, fig_dir / "repetitions.png")
            figs.append("figures/repetitions.png")
    path = out / "summary.md"
    write_text(path, markdown(study, cases, figs))
    return path
