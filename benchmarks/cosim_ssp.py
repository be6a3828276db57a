"""Wall time per communication step: our master beside fmpy.ssp.simulate_ssp on the exported SSP.

Run: ``python benchmarks/cosim_ssp.py [seconds_simulated] [system_file]`` (default 20 s of
``models/systems/human-sensor-fmu.toml`` at its 1 ms step). Our master: ``Master.run`` timed
alone (FMUs exchange by position, ``wpl_mbd.components.array_exchange``); building the system
and ``initialize`` are reported apart (the FMUs are already in the extraction cache by then).
simulate_ssp does its one-off work (reading the SSD, extracting the SSP and every FMU,
instantiating, freeing, removing the folders) inside the call, so it is run twice, for one
step and for N steps: per step = (T_N - T_1) / (N - 1), one-off = T_1 - per step. Both record
every step. One run each; the ratio is fmpy's per-step time over ours.
Isolation: the same system with ``isolate = true`` on every FMU slot (each FMU in a child
process, values over a pipe), timed like our master; the cost is the difference per step.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def bench_master(system_file: Path, steps: int) -> tuple[float, float]:
    from wpl_mbd.assembly import load_system

    start = time.perf_counter()
    built = load_system(system_file)
    master = built.master(record_every=1)
    master.initialize(0.0)
    setup = time.perf_counter() - start
    start = time.perf_counter()
    done = master.run(steps)
    per_step = (time.perf_counter() - start) / done
    master.terminate()
    assert done == steps and len(master.recorder) == steps
    return per_step, setup


def isolated_copy(system_file: Path) -> Path:
    """``system_file`` with ``isolate = true`` on every FMU slot, written beside it (its relative paths hold)."""
    path = system_file.with_name(f".{system_file.stem}-isolated.toml")
    path.write_text(system_file.read_text().replace('kind = "fmu"', 'kind = "fmu"\nisolate = true'))
    return path


def bench_fmpy(ssp: Path, steps: int, h: float) -> tuple[float, float]:
    from fmpy.ssp.simulation import simulate_ssp

    from wpl_mbd.cosim.ssp import ssp_parameter_set

    params = ssp_parameter_set(ssp)

    def run(n: int) -> float:
        # stop half a step early: fmpy loops while its accumulated time < stop_time
        start = time.perf_counter()
        rows = simulate_ssp(str(ssp), start_time=0.0, stop_time=(n - 0.5) * h, step_size=h, parameter_set=params)
        elapsed = time.perf_counter() - start
        assert len(rows) == n, (len(rows), n)
        return elapsed

    t1 = run(1)
    tn = run(steps)
    per_step = (tn - t1) / (steps - 1)
    return per_step, t1 - per_step


def bench_finite_check(system_file: Path, repeats: int = 200000) -> float:
    """Per-step cost of the master's finiteness check on this system's outputs (seconds)."""
    import math
    import timeit

    from wpl_mbd.assembly import load_system
    from wpl_mbd.components.array_exchange import ArrayExchange
    from wpl_mbd.cosim import Master

    master = Master(load_system(system_file).system, 1e-3)
    master.initialize(0.0)
    # what the master reads: a list from a component that exchanges by position, else a dict
    outputs = [
        c.output_values() if isinstance(c, ArrayExchange) and c.array_exchange() else c.get_outputs()
        for c in master.components
    ]
    master.terminate()

    def check():  # (as the master does)
        return [math.isfinite(sum(out) if type(out) is list else sum(out.values())) for out in outputs]

    empty = lambda: [out for out in outputs]  # noqa: E731  (the loop alone)
    return (
        min(timeit.repeat(check, number=repeats, repeat=5)) - min(timeit.repeat(empty, number=repeats, repeat=5))
    ) / repeats


def main(argv: list[str]) -> None:
    from wpl_mbd.assembly import load_system
    from wpl_mbd.cosim.ssp import export_ssp

    seconds = float(argv[1]) if len(argv) > 1 else 20.0
    system_file = Path(argv[2]) if len(argv) > 2 else ROOT / "models" / "systems" / "human-sensor-fmu.toml"
    built = load_system(system_file)
    h = built.spec.system.step_s
    steps = int(round(seconds / h))
    with tempfile.TemporaryDirectory() as tmp:
        ssp = export_ssp(built, Path(tmp) / f"{built.spec.system.name}.ssp")
        ours, ours_setup = bench_master(system_file, steps)
        theirs, theirs_setup = bench_fmpy(ssp, steps, h)
        isolated_file = isolated_copy(system_file)
        try:
            isolated, isolated_setup = bench_master(isolated_file, steps)
        finally:
            isolated_file.unlink()
    n_comp, n_conn = len(built.system.components), len(built.system.connections)
    print(
        f"{built.spec.system.name}: {n_comp} FMUs, {n_conn} connections, step {h * 1e3:g} ms, "
        f"{seconds:g} s simulated ({steps} steps)"
    )
    print(
        f"  wpl-mbd Master (Gauss-Seidel):     {ours * 1e6:8.2f} us/step  "
        f"({h / ours:7.1f}x real time); one-off load+initialize (FMUs already extracted) {ours_setup * 1e3:.1f} ms"
    )
    print(
        f"  fmpy.ssp.simulate_ssp (Jacobi):    {theirs * 1e6:8.2f} us/step  "
        f"({h / theirs:7.1f}x real time); one-off read+extract+instantiate+free {theirs_setup * 1e3:.1f} ms"
    )
    print(f"  ratio simulate_ssp / Master per step: {theirs / ours:.2f}")
    check = bench_finite_check(system_file)
    print(f"  of the Master's step: finiteness check of every output {check * 1e6:.3f} us ({check / ours:.1%})")
    print(
        f"  wpl-mbd Master, every FMU isolated: {isolated * 1e6:8.2f} us/step  "
        f"({h / isolated:7.1f}x real time); one-off start of {n_comp} child processes + initialize "
        f"{isolated_setup * 1e3:.1f} ms"
    )
    print(
        f"  cost of isolation: {(isolated - ours) * 1e6:.2f} us per step "
        f"({(isolated - ours) / n_comp * 1e6:.2f} us per step per FMU)"
    )


if __name__ == "__main__":
    main(sys.argv)
