"""The wpl-mbd FMUs (fmus/): build, validation, stand-alone runs against closed forms, a C host."""

from __future__ import annotations

import math
import shutil
import subprocess
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from wpl_mbd.errors import BuildError
from wpl_mbd.fmu_build import build_fmus, compile_shared_library, ensure_fmu, fmi_include_dir, model_names

NAMES = ("spring_human", "msd_human", "msd_human_delayed", "ft_sensor")
PAPER_PATH = dict(path_amplitude_m=0.2, path_omega_rad_per_m=10 * math.pi / 3, path_phase_rad=4 * math.pi / 3,
                  path_offset_m=0.44, path_x_start_m=-0.7, path_x_end_m=-0.1, plane_z_m=0.0)
EXPERIMENT_PATH = dict(path_amplitude_m=0.18, path_omega_rad_per_m=math.pi / 0.28, path_phase_rad=0.0,
                       path_offset_m=0.5, path_x_start_m=0.0, path_x_end_m=0.56, plane_z_m=0.0)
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


@pytest.fixture(scope="module")
def fmus():
    return build_fmus(NAMES)


class Slave:
    """An FMU driven by fmpy's FMU2Slave: set inputs, read outputs, step (the master's order)."""

    def __init__(self, path, params=None, inputs=None, t0=0.0):
        self.md = read_model_description(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dir = extract(path)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="test")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        for name, value in (params or {}).items():
            v = self.vars[name]
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(value)])
            else:
                self.fmu.setInteger([v.valueReference], [int(value)])
        if inputs:
            self.set(inputs)
        self.fmu.exitInitializationMode()

    def set(self, values):
        self.fmu.setReal([self.vars[n].valueReference for n in values], [float(v) for v in values.values()])

    def get(self, names):
        return self.fmu.getReal([self.vars[n].valueReference for n in names])

    def step(self, t, h):
        self.fmu.doStep(t, h)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def run(path, params, inputs_at, outputs, n, h, t0=0.0):
    """Outputs (n + 1 rows) at t0 + i h; ``inputs_at(t)`` gives the inputs set at each point first."""
    s = Slave(path, params, inputs_at(t0), t0)
    rows = []
    for i in range(n + 1):
        t = t0 + i * h
        s.set(inputs_at(t))
        rows.append(s.get(outputs))
        if i < n:
            s.step(t, h)
    s.close()
    return np.array(rows)


# ----------------------------------------------------------------------------- build, validation


def test_build_produces_every_fmu_with_sources(fmus):
    assert set(NAMES) <= set(model_names())
    for name, path in fmus.items():
        with zipfile.ZipFile(path) as zf:
            files = set(zf.namelist())
        md = read_model_description(str(path))
        sources = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert sources == ["fmi2_cs.c", f"{name}.c"]
        assert {"modelDescription.xml", f"binaries/linux64/{name}.so", "sources/fmi2Functions.h"} <= files
        assert {f"sources/{f}" for f in sources} <= files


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
    pos = np.array([(0.0, -0.5, 0.3, 0.05)], dtype=[("time", float), ("pos_x_m", float), ("pos_y_m", float),
                                                    ("pos_z_m", float)])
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
        out = simulate_fmu(str(fmus["spring_human"]), stop_time=3.0, output_interval=0.1, input=table,
                           start_values=params, output=["force_x_N", "force_y_N", "force_z_N"])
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
        out = run(str(fmus["spring_human"]), {**p, "target_mode": 1},
                  lambda t: {"pos_x_m": x, "pos_y_m": y, "pos_z_m": 0.0}, names, 1, 1e-3)[-1]
        assert out[3] == pytest.approx(s0, abs=1e-7)
        assert out[:2] == pytest.approx(-k * d * normal, abs=1e-7)
        assert out[2] == 0.0


def test_spring_fmu_equals_python_twin_on_random_points(fmus):
    from wpl_mbd.components.spring_human_reference import spring_force

    rng = np.random.default_rng(4)
    names = ["force_x_N", "force_y_N", "force_z_N"]
    for path, lo, hi in ((PAPER_PATH, (-0.9, 0.1, -0.1), (0.1, 0.8, 0.1)),
                         (EXPERIMENT_PATH, (-0.2, 0.2, -0.1), (0.8, 0.8, 0.1))):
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

MSD_NAMES = ["force_x_N", "force_y_N", "force_z_N", "voluntary_x_m", "voluntary_y_m", "hand_x_m",
             "iteration_period_s", "iteration_start_s"]


def held_robot(x, y, z):
    return np.array([(0.0, x, y, z)], dtype=[("time", float), ("pos_x_m", float), ("pos_y_m", float),
                                             ("pos_z_m", float)])


def test_msd_static_equilibrium_is_the_series_spring(fmus):
    """Voluntary motion finished, robot held: F = K K_c / (K + K_c) (X_v - X) on every axis."""
    p = EXPERIMENT_PATH
    params = {**p, "period_s": 0.4, "period_spread": 0.0, "stiffness_N_per_m": 250.0,
              "contact_stiffness_N_per_m": 1800.0}
    X = (0.31, 0.43, 0.02)
    out = simulate_fmu(str(fmus["msd_human"]), stop_time=3.0, output_interval=1e-3, input=held_robot(*X),
                       start_values=params, output=MSD_NAMES)
    k_series = 250.0 * 1800.0 / (250.0 + 1800.0)
    xv = (p["path_x_end_m"], y_d(p["path_x_end_m"], p), p["plane_z_m"])
    for axis, name in enumerate(["force_x_N", "force_y_N", "force_z_N"]):
        assert out[name][-1] == pytest.approx(k_series * (xv[axis] - X[axis]), abs=1e-6)
    assert out["force_x_N"][0] == 0.0  # the hand grips at the first step


def test_msd_voluntary_point_is_minimum_jerk_along_the_path(fmus):
    p = PAPER_PATH
    out = simulate_fmu(str(fmus["msd_human"]), stop_time=2.5, output_interval=1e-2, input=held_robot(-0.7, 0.44, 0),
                       start_values={"period_s": 2.0, "period_spread": 0.0}, output=MSD_NAMES)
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

    out = run(str(fmus["msd_human"]), {"seed": seed, "period_s": period, "period_spread": spread},
              inputs, names, 3500, 1e-3)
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
        return {"pos_x_m": -0.7 + 0.1 * t, "pos_y_m": 0.44 + 0.03 * math.sin(3 * t), "pos_z_m": 0.01 * t,
                "vel_x_m_per_s": 0.1, "vel_y_m_per_s": 0.09 * math.cos(3 * t), "vel_z_m_per_s": 0.01}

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
    table = np.array(list(zip(tt, *cols.values())),
                     dtype=[("time", float)] + [(n, float) for n in cols])
    params = {"noise_sigma_N": 0.0, "delay_s": delay, "quantum_N": q, "drift_N_per_s": drift,
              "bias_x_N": bias[0], "bias_y_N": bias[1], "bias_z_N": bias[2], "sample_rate_Hz": rate}
    out = simulate_fmu(str(fmus["ft_sensor"]), stop_time=0.5, output_interval=1e-3, input=table,
                       start_values=params, output=SENSOR_OUT)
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
    out = run(str(fmus["ft_sensor"]), {"noise_sigma_N": 0.05},
              lambda t: {"force_x_N": 450.0, "force_y_N": -1000.0, "force_z_N": 12.0 + 3 * t},
              SENSOR_OUT, 500, 1e-3)
    assert np.all(out[20:, 0] == 300.0) and np.all(out[20:, 1] == -300.0)
    z = out[:, 2] / 0.01
    assert np.abs(z - np.round(z)).max() < 1e-6
    assert len(np.unique(out[:, 2])) > 40


def noise_samples(fmus, seed, n=20000, sigma=0.1, quantum=0.0):
    """n samples (one per 10 ms step) of a constant 5 N on every axis."""
    return run(str(fmus["ft_sensor"]), {"seed": seed, "noise_sigma_N": sigma, "quantum_N": quantum},
               lambda t: {"force_x_N": 5.0, "force_y_N": 5.0, "force_z_N": 5.0}, SENSOR_OUT[:3], n, 0.01)[1:]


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

HOST_C = r"""
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%s %d %s] ", name, (int)status, category);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name); \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }
#define CHECK(call) if ((call) != fmi2OK) { fprintf(stderr, "failed: %s\n", #call); return 3; }

/* usage: host lib.so guid steps h [p:vr=value | i:vr=value | u:vr=value | y:vr]... */
int main(int argc, char **argv) {
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2ValueReference pvr[64], ivr[64], uvr[64], yvr[64];
    fmi2Real pval[64], uval[64], y[64];
    fmi2Integer ival[64];
    int np = 0, ni = 0, nu = 0, ny = 0, k, steps = atoi(argv[3]);
    double h = atof(argv[4]), t = 0.0;
    fmi2Component c;
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 1; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2SetReal) LOAD(fmi2SetInteger) LOAD(fmi2GetReal)
    LOAD(fmi2DoStep) LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
    for (k = 5; k < argc; k++) {
        char kind = argv[k][0];
        unsigned vr = (unsigned)strtoul(argv[k] + 2, NULL, 10);
        const char *eq = strchr(argv[k], '=');
        if (kind == 'p') { pvr[np] = vr; pval[np++] = atof(eq + 1); }
        if (kind == 'i') { ivr[ni] = vr; ival[ni++] = atoi(eq + 1); }
        if (kind == 'u') { uvr[nu] = vr; uval[nu++] = atof(eq + 1); }
        if (kind == 'y') { yvr[ny++] = vr; }
    }
    c = fmi2Instantiate("host", fmi2CoSimulation, argv[2], "file:///tmp", &cb, fmi2False, fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 4; }
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0))
    CHECK(fmi2EnterInitializationMode(c))
    CHECK(fmi2SetReal(c, pvr, np, pval))
    CHECK(fmi2SetInteger(c, ivr, ni, ival))
    CHECK(fmi2SetReal(c, uvr, nu, uval))
    CHECK(fmi2ExitInitializationMode(c))
    for (k = 0; k < steps; k++) {
        int j;
        CHECK(fmi2SetReal(c, uvr, nu, uval))
        CHECK(fmi2DoStep(c, t, h, fmi2True))
        t = (k + 1) * h;
        CHECK(fmi2GetReal(c, yvr, ny, y))
        printf("%.17g", t);
        for (j = 0; j < ny; j++) printf(" %.17g", y[j]);
        printf("\n");
    }
    CHECK(fmi2Terminate(c))
    fmi2FreeInstance(c);
    dlclose(lib);
    return 0;
}
"""


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    d = tmp_path_factory.mktemp("host")
    (d / "host.c").write_text(HOST_C)
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    subprocess.run([cc, "-O1", f"-I{fmi_include_dir()}", "-o", str(d / "host"), str(d / "host.c"), "-ldl"],
                   check=True, capture_output=True)
    return d


def run_host(host, fmu, args, steps=100, h=1e-3):
    """Run the C host on the extracted FMU; returns (md, rows of [t, outputs...])."""
    md = read_model_description(str(fmu))
    name = md.coSimulation.modelIdentifier
    unzip = host / name
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    argv = [str(host / "host"), str(unzip / "binaries" / "linux64" / f"{name}.so"), md.guid, str(steps), repr(h)]
    for kind, name_, value in args:
        argv.append(f"{kind}:{vr[name_]}" + ("" if value is None else f"={value!r}"))
    proc = subprocess.run(argv, capture_output=True, text=True, env={})
    assert proc.returncode == 0, proc.stderr
    return np.array([[float(v) for v in line.split()] for line in proc.stdout.splitlines()])


def test_c_host_runs_spring_and_sensor_without_python(fmus, host):
    x, y, z = -0.52, 0.3, 0.05
    rows = run_host(host, fmus["spring_human"], [("u", "pos_x_m", x), ("u", "pos_y_m", y), ("u", "pos_z_m", z),
                                                 ("p", "stiffness_N_per_m", 20.0), ("y", "force_x_N", None),
                                                 ("y", "force_y_N", None), ("y", "force_z_N", None)])
    assert rows.shape == (100, 4)
    np.testing.assert_allclose(rows[:, 1:], np.tile([0.0, 20 * (y_d(x, PAPER_PATH) - y), -20 * z], (100, 1)),
                               atol=1e-12)
    np.testing.assert_allclose(rows[:, 0], np.arange(1, 101) * 1e-3, atol=1e-15)
    rows = run_host(host, fmus["ft_sensor"], [("u", "force_x_N", 12.3456), ("u", "force_y_N", -3.2109),
                                              ("u", "force_z_N", 400.0), ("p", "noise_sigma_N", 0.0),
                                              ("p", "bias_x_N", 0.5), ("y", "measured_force_x_N", None),
                                              ("y", "measured_force_y_N", None), ("y", "measured_force_z_N", None)])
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
