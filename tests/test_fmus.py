"""The wpl-mbd FMUs (fmus/): build, validation, stand-alone runs against closed forms, a C host.

The generic checks run over every FMU the build finds (``model_names()``), a new one included."""

from __future__ import annotations

import math
import shutil
import subprocess
import warnings
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_harness import Slave, run, run_host

from wpl_mbd.errors import BuildError
from wpl_mbd.fmu_build import (
    CompilerWarning,
    build_fmus,
    compile_shared_library,
    ensure_fmu,
    fmi_include_dir,
    model_names,
)

NAMES = model_names()
PAPER_PATH = dict(
    path_amplitude_m=0.2,
    path_omega_rad_per_m=10 * math.pi / 3,
    path_phase_rad=4 * math.pi / 3,
    path_offset_m=0.44,
    path_x_start_m=-0.7,
    path_x_end_m=-0.1,
    plane_z_m=0.0,
)
EXPERIMENT_PATH = dict(
    path_amplitude_m=0.18,
    path_omega_rad_per_m=math.pi / 0.28,
    path_phase_rad=0.0,
    path_offset_m=0.5,
    path_x_start_m=0.0,
    path_x_end_m=0.56,
    plane_z_m=0.0,
)
M64 = 2**64 - 1


def y_d(s, p):
    return p["path_offset_m"] + p["path_amplitude_m"] * math.sin(p["path_omega_rad_per_m"] * s + p["path_phase_rad"])


def uniform(seed, counter):
    """splitmix64 output number counter + 1 of the stream seeded with seed, in [0, 1)."""
    z = (seed + (counter + 1) * 0x9E3779B97F4A7C15) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return ((z ^ (z >> 31)) >> 11) * 2.0**-53


def round_half_away(v):
    return math.copysign(math.floor(abs(v) + 0.5), v)


# ----------------------------------------------------------------------------- build, validation


def test_build_produces_every_fmu_with_sources(fmus):
    assert set(NAMES) <= set(model_names())
    for name, path in fmus.items():
        with zipfile.ZipFile(path) as zf:
            files = set(zf.namelist())
        md = read_model_description(str(path))
        sources = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert sources[:2] == ["fmi2_cs.c", "fmu_variables.c"] and f"{name}.c" in sources
        assert {"modelDescription.xml", f"binaries/linux64/{name}.so", "sources/fmi2Functions.h"} <= files
        assert {f"sources/{f}" for f in sources} | {"sources/fmu_variables.h", "sources/model.toml"} <= files


@pytest.mark.parametrize("name", NAMES)
def test_validate_fmu_finds_no_problem(fmus, name):
    assert validate_fmu(str(fmus[name])) == []
    md = read_model_description(str(fmus[name]), validate=True)
    assert md.coSimulation.modelIdentifier == name
    assert md.coSimulation.canHandleVariableCommunicationStepSize


@pytest.mark.parametrize("name", NAMES)
def test_c_defaults_equal_the_declared_start_values(fmus, name):
    s = Slave(str(fmus[name]))
    for v in s.md.modelVariables:
        if v.causality in ("parameter", "input"):
            got = s.get([v.name])[0] if v.type == "Real" else s.fmu.getInteger([v.valueReference])[0]
            assert got == float(v.start)
    s.close()


def test_rebuild_only_when_stale_and_force(tmp_path):
    first = build_fmus(["spring_human"], out_dir=tmp_path)["spring_human"]
    stamp = first.stat().st_mtime_ns
    assert build_fmus(["spring_human"], out_dir=tmp_path)["spring_human"].stat().st_mtime_ns == stamp
    assert build_fmus(["spring_human"], out_dir=tmp_path, force=True)["spring_human"].stat().st_mtime_ns >= stamp
    assert ensure_fmu("spring_human").is_file()


def test_missing_compiler_is_a_build_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.raises(BuildError, match="no C compiler: 'no-such-compiler-xyz' is not on PATH"):
        build_fmus(["spring_human"], out_dir=tmp_path, force=True)


def test_compile_error_quotes_the_compiler(tmp_path):
    bad = tmp_path / "bad.c"
    bad.write_text("int f(void) { return undeclared_name; }\n")
    with pytest.raises(BuildError) as err:
        compile_shared_library([bad], [fmi_include_dir()], tmp_path / "bad.so")
    assert "compiling bad.so failed" in str(err.value) and "undeclared_name" in str(err.value)


def test_fmpy_recompiles_the_source_fmu(fmus, tmp_path):
    """The SourceFiles list is complete: fmpy's CMake build of sources/ alone gives the same FMU."""
    if shutil.which("cmake") is None or subprocess.run(["cmake", "--version"], capture_output=True).returncode:
        pytest.skip("cmake is not available")
    from fmpy.build import build_platform_binary

    unzip = tmp_path / "spring"
    with zipfile.ZipFile(fmus["spring_human"]) as zf:
        zf.extractall(unzip)
    shutil.rmtree(unzip / "binaries")
    (tmp_path / "cmake-build").mkdir()
    try:
        build_platform_binary(unzip, build_dir=tmp_path / "cmake-build")
    except subprocess.CalledProcessError as e:
        pytest.skip(f"fmpy's cmake build does not run here: {e}")
    assert (unzip / "binaries" / "linux64" / "spring_human.so").is_file()
    pos = np.array(
        [(0.0, -0.5, 0.3, 0.05)], dtype=[("time", float), ("pos_x_m", float), ("pos_y_m", float), ("pos_z_m", float)]
    )
    out = simulate_fmu(str(unzip), stop_time=0.1, output_interval=0.05, input=pos, output=["force_y_N"])
    assert out["force_y_N"][-1] == pytest.approx(10 * (y_d(-0.5, PAPER_PATH) - 0.3), abs=1e-12)


# ----------------------------------------------------------------------------- spring_human


def test_spring_same_x_against_eq4_with_simulate_fmu(fmus):
    """Piecewise-constant positions (inside, left of, right of the path); F = K (X_h - X), Eq. 4."""
    points = [(-0.45, 0.31, 0.02), (-0.9, 0.5, -0.01), (0.2, 0.1, 0.0)]
    rows = []
    for i, p in enumerate(points):
        rows += [(float(i), *p), (i + 1.0, *p)]
    table = np.array(rows, dtype=[("time", float), ("pos_x_m", float), ("pos_y_m", float), ("pos_z_m", float)])
    for params, path in (({}, PAPER_PATH), ({"stiffness_N_per_m": 35.0, **EXPERIMENT_PATH}, EXPERIMENT_PATH)):
        out = simulate_fmu(
            str(fmus["spring_human"]),
            stop_time=3.0,
            output_interval=0.1,
            input=table,
            start_values=params,
            output=["force_x_N", "force_y_N", "force_z_N"],
        )
        k = params.get("stiffness_N_per_m", 10.0)
        for i, (x, y, z) in enumerate(points):
            row = out[np.argmin(abs(out["time"] - (i + 0.5)))]
            c = min(max(x, path["path_x_start_m"]), path["path_x_end_m"])
            assert row["force_x_N"] == pytest.approx(k * (c - x), abs=1e-12)
            assert row["force_y_N"] == pytest.approx(k * (y_d(c, path) - y), abs=1e-12)
            assert row["force_z_N"] == pytest.approx(k * (path["plane_z_m"] - z), abs=1e-12)


def test_spring_nearest_mode_is_normal_to_the_path(fmus):
    """A point displaced by d along the path normal at s0 is pulled back by K d along the normal.

    Golden-section search on the squared distance locates s to ~sqrt(machine eps), hence 1e-7.
    """
    p, k, d = EXPERIMENT_PATH, 10.0, 0.004
    names = ["force_x_N", "force_y_N", "force_z_N", "target_x_m"]
    for s0 in (0.1, 0.23, 0.4):
        slope = p["path_amplitude_m"] * p["path_omega_rad_per_m"] * math.cos(p["path_omega_rad_per_m"] * s0)
        normal = np.array([-slope, 1.0]) / math.hypot(slope, 1.0)
        x, y = np.array([s0, y_d(s0, p)]) + d * normal
        out = run(
            str(fmus["spring_human"]),
            {**p, "target_mode": 1},
            lambda t, x=x, y=y: {"pos_x_m": x, "pos_y_m": y, "pos_z_m": 0.0},
            names,
            1,
            1e-3,
        )[-1]
        assert out[3] == pytest.approx(s0, abs=1e-7)
        assert out[:2] == pytest.approx(-k * d * normal, abs=1e-7)
        assert out[2] == 0.0


def test_spring_fmu_equals_python_twin_on_random_points(fmus):
    from wpl_mbd.components.spring_human_reference import spring_force

    rng = np.random.default_rng(4)
    names = ["force_x_N", "force_y_N", "force_z_N"]
    for path, lo, hi in (
        (PAPER_PATH, (-0.9, 0.1, -0.1), (0.1, 0.8, 0.1)),
        (EXPERIMENT_PATH, (-0.2, 0.2, -0.1), (0.8, 0.8, 0.1)),
    ):
        for mode in (0, 1):
            params = {**path, "stiffness_N_per_m": 12.5, "target_mode": mode}
            pts = rng.uniform(lo, hi, size=(150, 3))
            s = Slave(str(fmus["spring_human"]), params)
            for i, x in enumerate(pts):
                s.set(dict(zip(["pos_x_m", "pos_y_m", "pos_z_m"], x)))
                got = s.get(names)
                assert got == pytest.approx(spring_force(x, params), abs=1e-9)
                s.step(i * 1e-3, 1e-3)
            s.close()


# ----------------------------------------------------------------------------- msd_human

MSD_NAMES = [
    "force_x_N",
    "force_y_N",
    "force_z_N",
    "voluntary_x_m",
    "voluntary_y_m",
    "hand_x_m",
    "iteration_period_s",
    "iteration_start_s",
]


def held_robot(x, y, z):
    return np.array(
        [(0.0, x, y, z)], dtype=[("time", float), ("pos_x_m", float), ("pos_y_m", float), ("pos_z_m", float)]
    )


def test_msd_static_equilibrium_is_the_series_spring(fmus):
    """Voluntary motion finished, robot held: F = K K_c / (K + K_c) (X_v - X) on every axis."""
    p = EXPERIMENT_PATH
    params = {
        **p,
        "period_s": 0.4,
        "period_spread": 0.0,
        "stiffness_N_per_m": 250.0,
        "contact_stiffness_N_per_m": 1800.0,
    }
    X = (0.31, 0.43, 0.02)
    out = simulate_fmu(
        str(fmus["msd_human"]),
        stop_time=3.0,
        output_interval=1e-3,
        input=held_robot(*X),
        start_values=params,
        output=MSD_NAMES,
    )
    k_series = 250.0 * 1800.0 / (250.0 + 1800.0)
    xv = (p["path_x_end_m"], y_d(p["path_x_end_m"], p), p["plane_z_m"])
    for axis, name in enumerate(["force_x_N", "force_y_N", "force_z_N"]):
        assert out[name][-1] == pytest.approx(k_series * (xv[axis] - X[axis]), abs=1e-6)
    assert out["force_x_N"][0] == 0.0  # the hand grips at the first step


def test_msd_voluntary_point_is_minimum_jerk_along_the_path(fmus):
    p = PAPER_PATH
    out = simulate_fmu(
        str(fmus["msd_human"]),
        stop_time=2.5,
        output_interval=1e-2,
        input=held_robot(-0.7, 0.44, 0),
        start_values={"period_s": 2.0, "period_spread": 0.0},
        output=MSD_NAMES,
    )
    x0, x1 = p["path_x_start_m"], p["path_x_end_m"]
    mid = out[np.argmin(abs(out["time"] - 1.0))]
    assert mid["voluntary_x_m"] == pytest.approx((x0 + x1) / 2, abs=1e-12)
    for row in out:
        tau = min(max(row["time"] / 2.0, 0.0), 1.0)
        xv = x0 + (x1 - x0) * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        assert row["voluntary_x_m"] == pytest.approx(xv, abs=1e-12)
        assert row["voluntary_y_m"] == pytest.approx(y_d(xv, p), abs=1e-12)


def test_msd_iterations_restart_with_seeded_periods_and_let_go(fmus):
    seed, period, spread = 11, 3.0, 0.3
    names = MSD_NAMES

    def inputs(t):
        k = 0 if t < 1.0 - 1e-9 else 1 if t < 2.0 - 1e-9 else 2
        learning = 0.0 if 2.5 - 1e-9 <= t < 3.0 - 1e-9 else 1.0
        return {"pos_x_m": -0.6, "pos_y_m": 0.45, "pos_z_m": 0.0, "iteration": k, "learning": learning}

    out = run(
        str(fmus["msd_human"]), {"seed": seed, "period_s": period, "period_spread": spread}, inputs, names, 3500, 1e-3
    )
    periods = [period * (1 + spread * (2 * uniform(seed, k) - 1)) for k in range(3)]
    assert len(set(periods)) == 3 and all(period * 0.7 <= T <= period * 1.3 for T in periods)
    col = {n: out[:, i] for i, n in enumerate(names)}
    for k, (start, check_at) in enumerate([(0.0, 0.5), (1.0, 1.5), (2.0, 2.2)]):
        i = int(round(check_at * 1000))
        assert col["iteration_period_s"][i] == pytest.approx(periods[k], rel=1e-12)
        assert col["iteration_start_s"][i] == pytest.approx(start, abs=1e-12)
    # the hand re-grips at the robot (x = -0.6 m) at each new iteration; the force restarts small
    assert abs(col["hand_x_m"][1001] + 0.6) < 1e-4 and abs(col["hand_x_m"][999] + 0.6) > 5e-3
    assert abs(col["force_x_N"][1001]) < 1.0 < abs(col["force_x_N"][999])
    # learning = 0 from 2.5 s: force exactly 0 from the next communication point on
    assert np.all(col["force_x_N"][2501:3001] == 0.0) and col["force_x_N"][3001] != 0.0


@pytest.mark.parametrize("d", [0.15, 0.0004])
def test_delayed_human_in_time_mode_is_the_undelayed_one(fmus, d):
    """Only the human's perception is delayed: the contact and the re-grip use the current robot
    inputs, and in time mode the voluntary motion does not use the robot, so model (c) = model (b)
    bit for bit, whatever the delay (also one shorter than the step), with a moving robot."""
    h, n = 1e-3, 1200

    def robot(t):
        t = max(t, 0.0)
        return {
            "pos_x_m": -0.7 + 0.1 * t,
            "pos_y_m": 0.44 + 0.03 * math.sin(3 * t),
            "pos_z_m": 0.01 * t,
            "vel_x_m_per_s": 0.1,
            "vel_y_m_per_s": 0.09 * math.cos(3 * t),
            "vel_z_m_per_s": 0.01,
        }

    params = {"period_s": 1.0, "period_spread": 0.0}
    names = ["force_x_N", "force_y_N", "force_z_N", "voluntary_x_m", "voluntary_y_m", "hand_x_m", "hand_y_m"]
    delayed = run(str(fmus["msd_human_delayed"]), {**params, "reaction_delay_s": d}, robot, names, n, h)
    undelayed = run(str(fmus["msd_human"]), params, robot, names, n, h)
    assert np.abs(delayed[:, :3]).max() > 1.0
    np.testing.assert_array_equal(delayed, undelayed)


# ----------------------------------------------------------------------------- ft_sensor

SENSOR_OUT = ["measured_force_x_N", "measured_force_y_N", "measured_force_z_N", "sample_time_s"]


def test_sensor_noise_free_is_the_quantized_held_delayed_input(fmus):
    rate, delay, q, drift = 100.0, 0.0137, 0.01, 0.037137
    bias = (0.012345, -0.207113, 0.331301)
    slopes, offsets = (7.313731, -3.117117, 0.777719), (1.234567, 0.432109, -2.222357)
    tt = np.array([0.0, 0.5])
    cols = {f"force_{a}_N": offsets[i] + slopes[i] * tt for i, a in enumerate("xyz")}
    table = np.array(list(zip(tt, *cols.values())), dtype=[("time", float)] + [(n, float) for n in cols])
    params = {
        "noise_sigma_N": 0.0,
        "delay_s": delay,
        "quantum_N": q,
        "drift_N_per_s": drift,
        "bias_x_N": bias[0],
        "bias_y_N": bias[1],
        "bias_z_N": bias[2],
        "sample_rate_Hz": rate,
    }
    out = simulate_fmu(
        str(fmus["ft_sensor"]), stop_time=0.5, output_interval=1e-3, input=table, start_values=params, output=SENSOR_OUT
    )
    checked = 0
    for row in out:
        k = math.floor(row["time"] * rate + 1e-9)
        tk = k / rate
        assert row["sample_time_s"] == pytest.approx(tk, abs=1e-12)
        for a in range(3):
            v = offsets[a] + slopes[a] * max(tk - delay, 0.0) + bias[a] + drift * tk
            if abs(abs(v / q - math.floor(v / q)) - 0.5) < 1e-6:
                continue  # a rounding tie: the last bit decides
            assert row[SENSOR_OUT[a]] == pytest.approx(q * round_half_away(v / q), abs=1e-12)
            checked += 1
    assert checked > 0.99 * 3 * len(out)


def test_sensor_saturates_and_quantizes(fmus):
    out = run(
        str(fmus["ft_sensor"]),
        {"noise_sigma_N": 0.05},
        lambda t: {"force_x_N": 450.0, "force_y_N": -1000.0, "force_z_N": 12.0 + 3 * t},
        SENSOR_OUT,
        500,
        1e-3,
    )
    assert np.all(out[20:, 0] == 300.0) and np.all(out[20:, 1] == -300.0)
    z = out[:, 2] / 0.01
    assert np.abs(z - np.round(z)).max() < 1e-6
    assert len(np.unique(out[:, 2])) > 40


def noise_samples(fmus, seed, n=20000, sigma=0.1, quantum=0.0):
    """n samples (one per 10 ms step) of a constant 5 N on every axis."""
    return run(
        str(fmus["ft_sensor"]),
        {"seed": seed, "noise_sigma_N": sigma, "quantum_N": quantum},
        lambda t: {"force_x_N": 5.0, "force_y_N": 5.0, "force_z_N": 5.0},
        SENSOR_OUT[:3],
        n,
        0.01,
    )[1:]


def test_sensor_noise_statistics_and_seed(fmus):
    n, sigma = 20000, 0.1
    a = noise_samples(fmus, 3, n, sigma)
    e = a - 5.0
    assert np.all(np.abs(e.mean(axis=0)) < 5 * sigma / math.sqrt(n))
    assert np.all(np.abs(e.std(axis=0) - sigma) < 5 * sigma / math.sqrt(2 * n))
    inside = (np.abs(e) < sigma).mean(axis=0)  # Gaussian: 68.27 %
    assert np.all(np.abs(inside - 0.6827) < 5 * math.sqrt(0.6827 * 0.3173 / n))
    corr = np.corrcoef(e.T)
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 5 / math.sqrt(n))
    np.testing.assert_array_equal(noise_samples(fmus, 3, 500, sigma), a[:500])
    other = noise_samples(fmus, 4, 500, sigma)
    assert np.mean(other != a[:500]) > 0.99
    q = noise_samples(fmus, 3, 5000, sigma, quantum=0.01) - 5.0  # quantisation keeps the mean
    assert np.all(np.abs(q.mean(axis=0)) < 5 * sigma / math.sqrt(5000))


def test_sensor_has_no_direct_feedthrough(fmus):
    s = Slave(str(fmus["ft_sensor"]), {"noise_sigma_N": 0.0})
    s.step(0.0, 0.01)
    before = s.get(SENSOR_OUT[:3])
    s.set({"force_x_N": 50.0})
    assert s.get(SENSOR_OUT[:3]) == before
    md = s.md
    assert all(u.dependencies == [] for u in md.outputs)
    s.close()


# ----------------------------------------------------------------------------- C host, no Python


def test_c_host_runs_spring_and_sensor_without_python(fmus, host):
    x, y, z = -0.52, 0.3, 0.05
    rows = run_host(
        host,
        fmus["spring_human"],
        [
            ("u", "pos_x_m", x),
            ("u", "pos_y_m", y),
            ("u", "pos_z_m", z),
            ("p", "stiffness_N_per_m", 20.0),
            ("y", "force_x_N", None),
            ("y", "force_y_N", None),
            ("y", "force_z_N", None),
        ],
    )
    assert rows.shape == (100, 4)
    np.testing.assert_allclose(
        rows[:, 1:], np.tile([0.0, 20 * (y_d(x, PAPER_PATH) - y), -20 * z], (100, 1)), atol=1e-12
    )
    np.testing.assert_allclose(rows[:, 0], np.arange(1, 101) * 1e-3, atol=1e-15)
    rows = run_host(
        host,
        fmus["ft_sensor"],
        [
            ("u", "force_x_N", 12.3456),
            ("u", "force_y_N", -3.2109),
            ("u", "force_z_N", 400.0),
            ("p", "noise_sigma_N", 0.0),
            ("p", "bias_x_N", 0.5),
            ("y", "measured_force_x_N", None),
            ("y", "measured_force_y_N", None),
            ("y", "measured_force_z_N", None),
        ],
    )
    np.testing.assert_allclose(rows[:, 1:], np.tile([12.85, -3.21, 300.0], (100, 1)), atol=1e-12)


@pytest.mark.parametrize("name", ["msd_human", "msd_human_delayed"])
def test_c_host_runs_the_msd_humans_like_fmpy(fmus, host, name):
    inputs = {"pos_x_m": -0.65, "pos_y_m": 0.41, "pos_z_m": 0.003, "vel_x_m_per_s": 0.02}
    params = {"period_s": 0.5, "period_spread": 0.2, "seed": 5}
    args = [("u", k, v) for k, v in inputs.items()] + [("p", k, float(v)) for k, v in params.items() if k != "seed"]
    args += [("i", "seed", 5)] + [("y", n, None) for n in ("force_x_N", "force_y_N", "force_z_N")]
    rows = run_host(host, fmus[name], args)
    ref = run(str(fmus[name]), params, lambda t: inputs, ["force_x_N", "force_y_N", "force_z_N"], 100, 1e-3)[1:]
    np.testing.assert_allclose(rows[:, 1:], ref, rtol=1e-13, atol=1e-13)
    assert np.all(np.isfinite(rows)) and np.abs(rows[-1, 1]) > 0.1


# ----------------------------------------------------------------------------- one declaration per FMU

TABLES_C = r"""
#include <stdio.h>
#include "wpl_fmu.h"
void wpl_log(Instance *c, fmi2Status s, const char *cat, const char *fmt, ...) { (void)c; (void)s; (void)cat; (void)fmt; }
int main(void) {
    int k;
    printf("id %s\nguid %s\n", MODEL_IDENTIFIER, MODEL_GUID);
    for (k = 0; k < N_REAL; k++) printf("Real %d %c %s %.17g\n", k, REAL_CAUSALITY[k], REAL_NAMES[k], REAL_START[k]);
#if N_INTEGER > 0
    for (k = 0; k < N_INTEGER; k++) printf("Integer %d %c %s %d\n", k, INTEGER_CAUSALITY[k], INTEGER_NAMES[k], INTEGER_START[k]);
#endif
    return 0;
}
"""
CAUSALITY_CODE = {"input": "i", "output": "o", "parameter": "p", "local": "l"}


@pytest.mark.parametrize("name", NAMES)
def test_generated_c_tables_agree_with_the_model_description(fmus, name, tmp_path):
    """The C tables compiled into the FMU (from its sources/) and its modelDescription.xml, read by
    fmpy: the same identity, and per value reference the same name, causality and start value."""
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    with zipfile.ZipFile(fmus[name]) as zf:
        zf.extractall(tmp_path)
    src = tmp_path / "sources"
    (tmp_path / "tables.c").write_text(TABLES_C)
    subprocess.run(
        [
            cc,
            "-Wall",
            "-Werror",
            f"-I{src}",
            "-o",
            str(tmp_path / "tables"),
            str(tmp_path / "tables.c"),
            str(src / "fmu_variables.c"),
            "-lm",
        ],
        check=True,
        capture_output=True,
    )
    lines = subprocess.run([str(tmp_path / "tables")], capture_output=True, text=True, check=True).stdout.splitlines()
    md = read_model_description(str(fmus[name]), validate=True)
    assert lines[0] == f"id {md.coSimulation.modelIdentifier}" and lines[1] == f"guid {md.guid}"
    expected = sorted(
        (v.type, v.valueReference, CAUSALITY_CODE[v.causality], v.name, float(v.start) if v.start is not None else 0.0)
        for v in md.modelVariables
    )
    got = sorted((t, int(vr), c, n, float(s)) for t, vr, c, n, s in (line.split() for line in lines[2:]))
    assert got == expected
    for type_ in ("Real", "Integer"):  # value references are 0..n-1 per type, no gaps
        refs = sorted(v.valueReference for v in md.modelVariables if v.type == type_)
        assert refs == list(range(len(refs)))


@pytest.mark.parametrize("name", NAMES)
def test_outputs_change_only_with_declared_dependencies(fmus, name):
    """Feedthrough: perturbing an input changes, at the same communication point, only the outputs
    whose ModelStructure lists it (checked after some steps of a moving robot, gripping hand)."""
    md = read_model_description(str(fmus[name]))
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    outputs = [v.variable.name for v in md.outputs]
    declared = {u.variable.name: {d.name for d in (u.dependencies or [])} for u in md.outputs}
    s = Slave(
        str(fmus[name]), {"progression_mode": 1} if "progression_mode" in {v.name for v in md.modelVariables} else {}
    )
    base = {v.name: 0.1 * (i + 1) for i, v in enumerate(inputs)}
    if "learning" in base:
        base["learning"] = 1.0
    for i in range(30):
        s.set(base)
        s.step(i * 1e-3, 1e-3)
    s.set(base)
    y0 = dict(zip(outputs, s.get(outputs)))
    for v in inputs:
        s.set({**base, v.name: base[v.name] + 0.01})
        y1 = dict(zip(outputs, s.get(outputs)))
        changed = {o for o in outputs if y1[o] != y0[o]}
        assert all(v.name in declared[o] for o in changed), (v.name, changed)
        s.set(base)
    s.close()


def test_every_fmu_builds_without_compiler_warnings(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", CompilerWarning)
        built = build_fmus(out_dir=tmp_path, force=True, werror=True)
    assert sorted(built) == sorted(NAMES)


def test_compiler_warnings_are_shown_and_werror_fails(tmp_path):
    src = tmp_path / "warn.c"
    src.write_text("int f(void) { int unused_variable_xyz; return 0; }\n")
    with pytest.warns(CompilerWarning, match="unused_variable_xyz"):
        compile_shared_library([src], [fmi_include_dir()], tmp_path / "warn.so", ["-Wall"])
    with pytest.raises(BuildError, match="unused_variable_xyz"):
        compile_shared_library([src], [fmi_include_dir()], tmp_path / "warn.so", ["-Wall", "-Werror"])


def test_results_are_bit_identical_to_the_hand_written_fmus(fmus):
    """The recorded runs of the FMUs before their variables were generated (tests/fmu_reference.py)."""
    from fmu_reference import CASES, DATA, run_all

    reference = np.load(DATA)
    runs = run_all(fmus)
    for case in CASES:
        assert runs[case].shape == reference[case].shape, case
        assert np.array_equal(runs[case].view(np.uint64), reference[case].view(np.uint64)), case


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("stiffness_N_per_m", -1.0, "stiffness_N_per_m = -1 is outside its declared range [0.0, inf]"),
        ("target_mode", 2, "target_mode = 2 is outside its declared range [0, 1]"),
    ],
)
def test_declared_ranges_are_checked_by_the_fmu(fmus, name, value, message):
    from wpl_mbd.components.fmu import FmuComponent
    from wpl_mbd.errors import ComponentError

    comp = FmuComponent("human", fmus["spring_human"], {name: value})
    with pytest.raises(ComponentError) as err:
        comp.initialize(0.0)
    assert message in str(err.value)
    comp.terminate()


def _model_dir(tmp_path, toml: str, c_body: str = ""):
    d = tmp_path / "tiny"
    d.mkdir()
    (d / "model.toml").write_text(toml)
    (d / "config.h").write_text("typedef struct { int unused; } ModelData;\n")
    (d / "tiny.c").write_text(
        '#include "wpl_util.h"\n'
        "void model_defaults(Instance *c) { (void)c; }\n"
        "fmi2Status model_initialize(Instance *c) { (void)c; return fmi2OK; }\n"
        "void model_outputs(Instance *c) { c->r[VR_Y] = c->r[VR_GAIN] * c->r[VR_U]; }\n"
        "fmi2Status model_do_step(Instance *c, double t, double h) { (void)c; (void)t; (void)h; return fmi2OK; }\n"
        "void model_free(Instance *c) { (void)c; }\n" + c_body
    )
    return d


TINY = """description = "y = gain u"
sources = ["tiny.c"]
[variables]
u = {causality = "input", unit = "1", start = 0.5, description = "input"}
y = {causality = "output", unit = "1", depends = ["u"], description = "output"}
gain = {causality = "parameter", unit = "1", start = 3.0, min = -10.0, max = 10.0, description = "gain"}
"""


def test_a_model_without_integer_variables_builds_warning_free(tmp_path):
    """No Integer variables: no dummy arrays, -Wall -Wextra -Werror, fmi2SetInteger is an error."""
    from wpl_mbd.fmu_build import build_model_dir

    fmu = build_model_dir(_model_dir(tmp_path, TINY), tmp_path / "out", werror=True)
    assert validate_fmu(str(fmu)) == []
    s = Slave(str(fmu), {"gain": -2.0}, {"u": 1.5})
    assert s.get(["y"]) == [-3.0]
    with pytest.raises(FMICallException):
        s.fmu.setInteger([0], [1])
    s.close()
    md = read_model_description(str(fmu))
    assert [(v.name, v.valueReference, v.min, v.max) for v in md.modelVariables] == [
        ("u", 0, None, None),
        ("y", 1, None, None),
        ("gain", 2, "-10.0", "10.0"),
    ]


def test_adding_a_parameter_is_one_line_and_changes_the_guid(tmp_path):
    from wpl_mbd.fmu_build import build_model_dir

    d = _model_dir(tmp_path, TINY)
    first = read_model_description(str(build_model_dir(d, tmp_path / "a")))
    (d / "model.toml").write_text(
        TINY.replace(
            "gain = {", 'offset = {causality = "parameter", unit = "1", start = 0.25, description = "offset"}\ngain = {'
        )
    )
    second = read_model_description(str(build_model_dir(d, tmp_path / "b")))
    assert first.guid != second.guid
    names = {v.name: (v.valueReference, v.causality) for v in second.modelVariables}
    assert names == {"u": (0, "input"), "y": (1, "output"), "offset": (2, "parameter"), "gain": (3, "parameter")}
    assert [d.name for d in second.outputs[0].dependencies] == ["u"]


@pytest.mark.parametrize(
    "line, key, allowed",
    [
        (
            'z = {causality = "output", unit = "1", description = "no depends"}',
            "variables.z.depends",
            "required for an output",
        ),
        ('z = {causality = "parameter", unit = "furlong", start = 1.0}', "variables.z.unit", "one of"),
        ('z = {causality = "parameter", unit = "1"}', "variables.z.start", "required for an parameter"),
        ('z = {causality = "parameter", start = 5.0, max = 1.0}', "variables.z.start", "outside [min, max]"),
        ('z = {causality = "output", depends = ["gain"]}', "variables.z.depends", "not an input"),
    ],
)
def test_declaration_errors_name_the_file_and_key(tmp_path, line, key, allowed):
    from wpl_mbd.errors import ConfigError
    from wpl_mbd.fmu_declaration import load_declaration

    d = _model_dir(tmp_path, TINY + line + "\n")
    with pytest.raises(ConfigError) as err:
        load_declaration(d)
    assert err.value.key == key and allowed in err.value.allowed and str(d / "model.toml") in str(err.value)
