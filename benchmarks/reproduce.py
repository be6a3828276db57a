"""Wall time of `wpl-mbd reproduce paper-sim` and the master's simulated steps per second.

Run: python benchmarks/reproduce.py
"""

import subprocess
import sys
import tempfile
import time

from wpl_mbd.config import load_scenario
from wpl_mbd.report.results import write_results
from wpl_mbd.reproduce import run_methods


def main() -> None:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "wpl_mbd.cli", "reproduce", "paper-sim", "--out", out, "--no-progress"],
            check=True,
            capture_output=True,
        )
        cli_s = time.perf_counter() - t0
    scenario = load_scenario("paper-sim")
    t0 = time.perf_counter()
    runs = run_methods(scenario, ("proposed", "adam", "ilc", "none"), progress=False)
    sim_s = time.perf_counter() - t0
    steps = sum(r.steps for r in runs.values())
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        write_results(scenario, runs, out)
        write_s = time.perf_counter() - t0
    print(f"reproduce paper-sim (4 methods x {scenario.scenario.iterations} iterations), whole command: {cli_s:.2f} s")
    print(
        f"  simulation only: {sim_s:.3f} s for {steps} master steps = {steps / sim_s:,.0f} steps/s "
        f"({1e6 * sim_s / steps:.1f} us per step, 3 components)"
    )
    print(f"  metrics, CSV and figures: {write_s:.2f} s")


if __name__ == "__main__":
    main()
