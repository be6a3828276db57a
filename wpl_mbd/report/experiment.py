"""Outputs of a co-simulated system run: metrics, time series, Fig. 7a, 8a, 9 and Table II."""

from __future__ import annotations

from pathlib import Path

from . import figures, outputs


def table2_markdown(name: str, rows: list[dict]) -> str:
    """Table II: the period of each iteration (s)."""
    head = "| " + " | ".join(f"T{r['iteration']}" for r in rows) + " |"
    sep = "|" + "---|" * len(rows)
    vals = "| " + " | ".join(f"{r['period_s']:.2f}" for r in rows) + " |"
    paper = ("\nPaper (Table II, one human subject): | 32.49 | 52.85 | 56.77 | 56.04 | 53.34 |\n")
    return f"# {name}: iteration periods (Table II)\n\n{head}\n{sep}\n{vals}\n{paper}"


def write_system_results(name: str, run, metrics: dict, path, out: Path) -> None:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    outputs.write_metrics(out / "metrics.json", name, {run.method: metrics})
    outputs.write_timeseries(out, run)
    panel = "b" if run.method == "none" else "a"  # the paper: (a) proposed method, (b) impedance control
    figures.fig4_paths({run.method: run}, path, out / f"fig7{panel}-paths.png")
    figures.fig8_force_over_time(run, out / f"fig8{panel}-force.png", f"({run.method})")
    figures.fig9_per_iteration({run.method: metrics["iterations"]}, out / "fig9-per-iteration.png")
    (out / "table2-periods.md").write_text(table2_markdown(name, metrics["iterations"]))
