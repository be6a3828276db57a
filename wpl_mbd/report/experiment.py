"""Outputs of a co-simulated system run: metrics, time series, Fig. 7a, 8a, 9 and Table II."""

from __future__ import annotations

from pathlib import Path

from ..runs import atomic
from . import figures, outputs

#: Table II of the paper: the iteration periods (s) of its one human subject
TABLE2_PAPER_S = (32.49, 52.85, 56.77, 56.04, 53.34)


def table2_markdown(name: str, rows: list[dict]) -> str:
    """Table II side by side: the paper's period and ours per iteration, with our mean path error,
    maximum force and Adam updates, and whether the paper's ordering holds (T1 < T2, T2.. in its band)."""
    lines = [
        f"# {name}: iteration periods (Table II), paper vs ours",
        "",
        "| iteration | paper T (s) | ours T (s) | ours - paper (s) | mean path error (mm) | max force (N) "
        "| Adam updates |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        k = int(r["iteration"])
        paper = TABLE2_PAPER_S[k - 1] if k <= len(TABLE2_PAPER_S) else None
        diff = f"{r['period_s'] - paper:+.2f}" if paper is not None else "-"
        lines.append(
            f"| {k} | {paper if paper is not None else '-'} | {r['period_s']:.2f} | {diff} "
            f"| {1000 * r['mean_path_error_m']:.1f} | {r['max_force_N']:.2f} | {r['waypoints_added']} |"
        )
    periods = [r["period_s"] for r in rows]
    lo, hi = min(TABLE2_PAPER_S[1:]), max(TABLE2_PAPER_S[1:])
    lines.append("")
    if len(periods) >= 2:
        band = [p for p in periods[1:] if lo <= p <= hi]
        lines.append(
            f"Paper's ordering: T1 < T2 {'holds' if periods[0] < periods[1] else 'does not hold'} "
            f"({periods[0]:.2f} s vs {periods[1]:.2f} s); {len(band)} of {len(periods) - 1} periods from "
            f"iteration 2 on are within the paper's {lo}-{hi} s."
        )
    lines.append(
        "Paper: Table II, one human subject; the human leads iteration 1 (Section V-B). "
        'Readings: docs/paper-notes.md, "Who leads".'
    )
    return "\n".join(lines) + "\n"


def write_system_results(
    name: str, run, metrics: dict, path, out: Path, status: str | None = None, timeseries: bool = True
) -> None:
    """metrics.json, the time series (unless already streamed there), Fig. 7, 8, 9 and Table II;
    ``status`` marks an unfinished run."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    outputs.write_metrics(out / "metrics.json", name, {run.method: metrics}, status)
    if timeseries:
        outputs.write_timeseries(out, run)
    panel = "b" if run.method == "none" else "a"  # the paper: (a) proposed method, (b) impedance control
    outputs.figure(figures.fig4_paths, out / f"fig7{panel}-paths.png", {run.method: run}, path)
    outputs.figure(lambda o: figures.fig8_force_over_time(run, o, f"({run.method})"), out / f"fig8{panel}-force.png")
    outputs.figure(figures.fig9_per_iteration, out / "fig9-per-iteration.png", {run.method: metrics["iterations"]})
    atomic.write_text(
        out / "table2-periods.md", outputs.unfinished_banner(status) + table2_markdown(name, metrics["iterations"])
    )
