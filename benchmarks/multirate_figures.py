"""What multi-rate changes in the figures: per-iteration path error and force of a system file run
with every component at the base step (1 kHz) and with the components' own ``step_s``.

Run: ``python benchmarks/multirate_figures.py [system_file] [iterations] [base|multi|both]``
(default ``models/systems/paper-experiment.toml``, its iterations, both). Prints, per run and
iteration: mean / max path error (m), mean / max measured force (N), period (s), and the wall
time of the run. The runs are full co-simulations (minutes of CPU each for paper-experiment).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(system_file: Path, base_rate: bool, iterations: int | None) -> None:
    from wpl_mbd.assembly import load_system
    from wpl_mbd.report.metrics import method_metrics

    built = load_system(system_file, iterations=iterations, base_rate=base_rate)
    rates = ", ".join(f"{n} {built.spec.component_step_s(n) * 1e3:g} ms" for n in built.spec.components)
    start = time.perf_counter()
    result = built.run()
    wall = time.perf_counter() - start
    label = "1 kHz everywhere" if base_rate else "multi-rate"
    print(
        f"{built.spec.system.name}, {label} ({rates}): {result.steps} steps in {wall:.0f} s wall "
        f"({result.steps * built.spec.system.step_s / wall:.1f}x real time){'; error: ' + result.error if result.error else ''}"
    )
    metrics = method_metrics(built.scenario, result)
    print("  iteration  mean_path_error_m  max_path_error_m  mean_force_N  max_force_N  period_s")
    for r in metrics["iterations"]:
        print(
            f"  {r['iteration']:9d}  {r['mean_path_error_m']:17.4f}  {r['max_path_error_m']:16.4f}  "
            f"{r['mean_force_N']:12.2f}  {r['max_force_N']:11.2f}  {r['period_s']:8.1f}"
        )
    sys.stdout.flush()


def main(argv: list[str]) -> None:
    system_file = Path(argv[1]) if len(argv) > 1 else ROOT / "models" / "systems" / "paper-experiment.toml"
    iterations = int(argv[2]) if len(argv) > 2 else None
    which = argv[3] if len(argv) > 3 else "both"
    if which in ("base", "both"):
        run(system_file, True, iterations)
    if which in ("multi", "both"):
        run(system_file, False, iterations)


if __name__ == "__main__":
    main(sys.argv)
