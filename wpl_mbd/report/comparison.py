"""comparison.md: our reproduction beside the paper's Section IV claims, one verdict per row."""

from __future__ import annotations

PAPER_ITERATIONS = {"proposed": 3, "adam": 5, "ilc": 7}
#: why proposed and Adam-only converge at the same iteration, and what separates them below the threshold
TIE_NOTE = 'docs/paper-notes.md §16, "What the faithful reading gives"'


def _fmt(k: int | None) -> str:
    return "not within the run" if k is None else str(k)


def _rank(a: int | None, b: int | None) -> str:
    """Whether a converges in fewer iterations than b (None = not within the run); ``tie`` if at the same one."""
    if a is None and b is None:
        return "undetermined (neither within the run)"
    if a is None:
        return "no"
    if a == b:
        return f"tie (both at iteration {a})"
    return "yes" if (b is None or a < b) else "no"


def _order_verdict(c: dict[str, int | None]) -> str:
    p, a, i = c["proposed"], c["adam"], c["ilc"]
    pa = f"tie (both at iteration {p}; {TIE_NOTE})" if p is not None and p == a else _rank(p, a)
    return f"proposed < adam: {pa}; adam < ilc: {_rank(a, i)}"


def _iterations_verdict(method: str, conv: dict[str, int | None]) -> str:
    """Our iterations to converge against the paper's, and a tie of proposed and Adam-only."""
    k, paper = conv[method], PAPER_ITERATIONS[method]
    verdict = (
        "matches"
        if k == paper
        else ("faster than the paper" if k is not None and k < paper else "slower than the paper")
    )
    other = {"proposed": "adam", "adam": "proposed"}.get(method)
    if other is not None and k is not None and k == conv[other]:
        verdict += f"; tie with {other} ({TIE_NOTE})"
    return verdict


def comparison_markdown(scenario_name: str, metrics: dict, criterion: str, tolerance_m: float, iterations: int) -> str:
    """comparison.md of ``metrics`` (metrics.json's ``methods``: the four methods) under ``criterion``."""
    conv = {m: metrics[m]["iterations_to_converge"] for m in PAPER_ITERATIONS}
    alt = {m: metrics[m]["iterations_to_converge_alternative"] for m in PAPER_ITERATIONS}
    f3 = {
        m: (metrics[m]["iterations"][2]["max_force_N"] if len(metrics[m]["iterations"]) >= 3 else None)
        for m in (*PAPER_ITERATIONS, "none")
    }
    alt_name = "mean_path_error" if criterion == "force_function_zero" else "force_function_zero"
    lines = [
        f"# {scenario_name}: reproduction beside the paper (Section IV)",
        "",
        *(
            []
            if scenario_name == "paper-sim"
            else [
                "Note: the paper's figures in this table are those of its Section IV simulation (paper-sim); "
                "this scenario has other parameters, so the paper column is a reference, not a target.",
                "",
            ]
        ),
        f'Criterion for `iterations_to_converge`: `{criterion}` (docs/paper-notes.md, "Convergence"); '
        f"alternative shown beside it: `{alt_name}` (tolerance {tolerance_m} m where it applies). "
        f"{iterations} iterations per method.",
        "",
        "| quantity | paper | ours | alternative criterion | verdict |",
        "|---|---|---|---|---|",
    ]
    for m, paper in PAPER_ITERATIONS.items():
        lines.append(
            f"| iterations to converge, {m} | {paper} | {_fmt(conv[m])} | {_fmt(alt[m])} | {_iterations_verdict(m, conv)} |"
        )
    lines.append(
        f"| ordering proposed < adam < ilc | 3 < 5 < 7 | {_fmt(conv['proposed'])}, {_fmt(conv['adam'])}, "
        f"{_fmt(conv['ilc'])} | {_fmt(alt['proposed'])}, {_fmt(alt['adam'])}, {_fmt(alt['ilc'])} | "
        f"{_order_verdict(conv)} (alternative: {_order_verdict(alt)}) |"
    )
    if f3["proposed"] is not None:
        under = f3["proposed"] < 1.0
        below = all(f3[m] is not None and f3["proposed"] < f3[m] for m in ("adam", "ilc"))
        lines.append(
            f"| max force in iteration 3, proposed | < 1 N | {f3['proposed']:.3f} N | | "
            f"{'holds' if under else 'does not hold'} |"
        )
        others = ", ".join(f"{m} {f3[m]:.3f} N" for m in ("adam", "ilc", "none") if f3[m] is not None)
        lines.append(
            f"| max force in iteration 3, others | larger than proposed | {others} | | "
            f"{'holds' if below else 'does not hold'} |"
        )
    lines += ["", "## Per-iteration figures", ""]
    for m in (*PAPER_ITERATIONS, "none"):
        lines.append(f"### {m}")
        lines.append("")
        lines.append(
            "| t | eps_t (N) | max F (N) | mean F (N) | mean path error (m) | max path error (m) | period (s) | P* added |"
        )
        lines.append("|---|---|---|---|---|---|---|---|")
        for r in metrics[m]["iterations"]:
            lines.append(
                f"| {r['iteration']} | {r['force_function']:.3f} | {r['max_force_N']:.3f} | {r['mean_force_N']:.3f} "
                f"| {r['mean_path_error_m']:.4f} | {r['max_path_error_m']:.4f} | {r['period_s']:.2f} "
                f"| {r['waypoints_added']} |"
            )
        if metrics[m].get("error"):
            lines.append(f"\nThe run stopped early: {metrics[m]['error']}")
        lines.append("")
    return "\n".join(lines) + "\n"
