"""Study throughput: cases per minute with 1 and 2 workers, through the process pool (one process
per case) and a Dask LocalCluster, for the spring-human system (paper-sim, plain Python) and
the DART system (paper-experiment); the 1 -> 2 worker scaling efficiency (rate_2 / (2 rate_1)).

Time is taken from the first case's start to the last case's end (a LocalCluster's start-up is
printed apart). The figures depend on how loaded the machine is: say so when you quote them.

Run: python benchmarks/sweep.py [--quick] [--cases N]
  --quick: DART cases end after 10 s of simulated time (the step limit of a short iteration
           timeout; recorded as failed cases, which is the same work per case for the benchmark)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SYSTEMS = {
    "spring-human (paper-sim, Python)": (
        "models/systems/paper-sim-python.toml",
        "human.stiffness_N_per_m",
        (8.0, 14.0),
        8,
    ),
    "DART (paper-experiment)": ("models/systems/paper-experiment.toml", "human.stiffness_N_per_m", (180.0, 220.0), 1),
}


def _study(
    directory: Path, system: str, key: str, span: tuple[float, float], n: int, iterations: int, quick_dart: bool
) -> Path:
    extra = ""
    if quick_dart:
        extra = '\n[[vary]]\nkey = "scenario.simulation.iteration_timeout_s"\nvalues = [10.0]\n'
    path = directory / "bench.toml"
    path.write_text(
        f"""
[study]
name = "bench"
description = "benchmark"
system = "{ROOT / system}"
iterations = {iterations}
metrics = ["mean_path_error_m"]

[[vary]]
key = "{key}"
grid = {{ start = {span[0]}, stop = {span[1]}, num = {n}, spacing = "linear" }}
"""
        + extra
    )
    return path


def _time(study, executor) -> tuple[float, int]:
    """Wall seconds from the first case's start to the last case's end, and the failed count."""
    marks = {"t0": None, "t1": None, "failed": 0}

    def on_start(case):
        if marks["t0"] is None:
            marks["t0"] = time.perf_counter()

    def on_done(case, result):
        marks["t1"] = time.perf_counter()
        marks["failed"] += bool(result.get("error"))

    executor.run(study.cases, str(study.file), on_start, on_done)
    return marks["t1"] - marks["t0"], marks["failed"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short DART cases (10 s simulated)")
    parser.add_argument("--cases", type=int, default=8, help="cases per measurement (default 8; DART: 4)")
    args = parser.parse_args()
    from wpl_mbd.studies.cases import expand
    from wpl_mbd.studies.executors import DaskCluster, ProcessPerCase

    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} (figures taken under this load)")
    print(
        f"{'system':36s} {'executor':16s} {'workers':>7s} {'cases':>5s} {'wall s':>8s} {'cases/min':>10s} "
        f"{'1->2 efficiency':>16s}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for label, (system, key, span, iterations) in SYSTEMS.items():
            dart = "DART" in label
            n = max(2, args.cases // 2) if dart else args.cases
            study = expand(_study(Path(tmp), system, key, span, n, iterations, dart and args.quick))
            for name in ("process pool", "LocalCluster"):
                rates = {}
                for workers in (1, 2):
                    if name == "process pool":
                        executor = ProcessPerCase(workers)
                    else:
                        executor = DaskCluster("local", workers)
                    wall, failed = _time(study, executor)
                    rates[workers] = 60.0 * n / wall
                    eff = f"{100 * rates[2] / (2 * rates[1]):.0f} %" if workers == 2 else ""
                    note = f" ({failed} failed)" if failed and not (dart and args.quick) else ""
                    print(
                        f"{label:36s} {name:16s} {workers:7d} {n:5d} {wall:8.1f} {rates[workers]:10.1f} "
                        f"{eff:>16s}{note}",
                        flush=True,
                    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
