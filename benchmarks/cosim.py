"""Co-simulation speed: paper-experiment with every component at the 1 ms base step and multi-rate
(the file's own rates: sensor and controller at 100 Hz), each with its real-time factor and the
share of wall time per component and of the master; the DART component per step beside DART's
own calls (CPU time: the machine may be shared; wall-clock real-time factors printed beside);
the DART Sawyer's `real` plant preset (paper-experiment-real-robot: payload, friction,
model error, delay, noise) beside the ideal one; then an FMU-only system: our master beside
fmpy.ssp.simulate_ssp.

Run: python benchmarks/cosim.py [seconds_simulated]   (default 30 s of the first iteration)
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


#: The clock of the per-component split: CPU time of this process (a loaded machine's other
#: processes do not land in whichever component was running when the scheduler took the CPU).
CLOCK = time.process_time


def _timer(function, totals, name, calls):
    def wrapper(*args):
        start = CLOCK()
        try:
            return function(*args)
        finally:
            totals[name] += CLOCK() - start
            calls[name] += 1

    return wrapper


def timer_bias(n: int = 200000) -> float:
    """CPU time one wrapped call adds inside its own interval (the clock reads, the wrapper):
    the mean interval of a wrapped no-op; subtracted per call from the component figures."""
    totals: dict = defaultdict(float)
    noop = _timer(lambda *args: None, totals, "noop", defaultdict(int))
    for _ in range(n):
        noop()
    return totals["noop"] / n


def _timed(comp, totals, calls):
    """Wrap a component's per-step methods (dicts and, where it has them, arrays) with CPU-time accumulators."""
    for method in ("set_inputs", "get_outputs", "do_step", "output_values"):
        if hasattr(comp, method):
            setattr(comp, method, _timer(getattr(comp, method), totals, comp.name, calls))
    if hasattr(comp, "input_setter"):  # the setters the master resolves once
        inner = comp.input_setter
        comp.input_setter = lambda names, _inner=inner: _timer(_inner(names), totals, comp.name, calls)


def _run(seconds: float, timed: bool, system: str = "paper-experiment", base_rate: bool = False):
    """(wall, CPU) time of ``seconds`` of a system file; (per-component CPU totals, timed calls) if ``timed``."""
    from wpl_mbd.assembly import load_system

    built = load_system(ROOT / "models" / "systems" / f"{system}.toml", base_rate=base_rate)
    h = built.spec.system.step_s
    totals: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)
    if timed:
        for comp in built.system.components.values():
            _timed(comp, totals, calls)
    master = built.master()
    master.initialize(0.0)
    steps = int(round(seconds / h))
    start, cpu = time.perf_counter(), time.process_time()
    master.run(steps)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    master.terminate()
    return wall, cpu, (totals, calls), steps, h, built


def bench_experiment(
    seconds: float, system: str = "paper-experiment", base_rate: bool = False, repeats: int = 2
) -> dict:
    """Print the figures of one system file (best of ``repeats`` runs each); return the per-step
    CPU time of each component (s) and the real-time factors (keys "rtf_wall", "rtf_cpu")."""
    runs = [_run(seconds, False, system, base_rate) for _ in range(repeats)]
    wall, cpu = min(r[0] for r in runs), min(r[1] for r in runs)
    steps, h, built = runs[0][3:]
    timed = min((_run(seconds, True, system, base_rate) for _ in range(repeats)), key=lambda r: r[1])
    cpu_timed, (measured, calls) = timed[1], timed[2]
    bias = min(timer_bias() for _ in range(3))
    # each component's CPU time less what its timers added inside their intervals
    totals = {name: t - bias * calls[name] for name, t in measured.items()}
    rates = ", ".join(f"{n} {built.spec.component_step_s(n) * 1e3:g} ms" for n in built.system.order)
    label = "every component at the base step" if base_rate else ("multi-rate" if built.spec.multi_rate else "one rate")
    print(
        f"{system}, {label} ({rates}); base step {h * 1e3:g} ms, {seconds:g} s simulated ({steps} steps), "
        f"best of {repeats}"
    )
    print(
        f"  real-time factor: {seconds / wall:.1f}x wall ({wall / steps * 1e6:.1f} us per base step), "
        f"{seconds / cpu:.1f}x CPU ({cpu / steps * 1e6:.1f} us)"
    )
    print(
        f"  share of CPU time (timed run, {cpu_timed / steps * 1e6:.1f} us per base step; the components' figures "
        f"less their timers' own {bias * 1e6:.2f} us per timed call):"
    )
    for name, t in sorted(totals.items(), key=lambda kv: -kv[1]):
        print(f"    {name:10s} {100 * t / cpu_timed:5.1f} %  ({t / steps * 1e6:6.1f} us per base step)")
    rest = cpu_timed - sum(totals.values())
    print(
        f"    {'master':10s} {100 * rest / cpu_timed:5.1f} %  ({rest / steps * 1e6:6.1f} us per base step, "
        "incl. recording and all of the timers' own cost)"
    )
    return {**{name: t / steps for name, t in totals.items()}, "rtf_wall": seconds / wall, "rtf_cpu": seconds / cpu}


def bench_rates(seconds: float) -> dict:
    """paper-experiment at 1 kHz everywhere and multi-rate, then the DART component beside DART's calls."""
    from dart_step import bench_dart_alone

    single = bench_experiment(seconds, base_rate=True)
    multi = bench_experiment(seconds)
    print(
        f"multi-rate / 1 kHz everywhere: {multi['rtf_wall'] / single['rtf_wall']:.2f}x (wall), "
        f"{multi['rtf_cpu'] / single['rtf_cpu']:.2f}x (CPU); aim: multi-rate >= 20x real time, now "
        f"{multi['rtf_wall']:.1f}x wall, {multi['rtf_cpu']:.1f}x CPU"
    )
    dart = min(bench_dart_alone(min(seconds, 5.0), CLOCK, ext_force=True) for _ in range(3))
    robot = multi["robot"]
    print(
        f"DART Sawyer component {robot * 1e6:.1f} us CPU per 1 ms step (multi-rate run, with its protocol "
        f"calls); DART's own calls (World.step, setForces, setExtForce and the law's queries: getPositions, "
        f"getVelocities, getJacobian, getTransform, getMassMatrix, getJacobianClassicDeriv, "
        f"getCoriolisAndGravityForces) {dart * 1e6:.1f} us: {robot / dart:.2f}x "
        f"(aim <= 1.5x)"
    )
    return single


def bench_plants(seconds: float, ideal: dict) -> None:
    """The DART component's speed with the `real` preset beside the ideal one (both at 1 kHz everywhere)."""
    real = bench_experiment(seconds, "paper-experiment-real-robot")
    a, b = ideal["robot"] * 1e6, real["robot"] * 1e6
    print(
        f"DART Sawyer per 1 ms step (CPU): ideal plant {a:.1f} us, real preset {b:.1f} us ({b / a:.2f}x; "
        f"{1e3 / a:.1f}x and {1e3 / b:.1f}x real time for the component alone)"
    )


def main(argv: list[str]) -> None:
    seconds = float(argv[1]) if len(argv) > 1 else 30.0
    bench_plants(seconds, bench_rates(seconds))
    import cosim_ssp

    cosim_ssp.main(["cosim_ssp.py"])


if __name__ == "__main__":
    main(sys.argv)
