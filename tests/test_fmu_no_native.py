"""Issue 20: `check --no-native` and `export-ssp` validate an FMU without running its code.

The FMU here is the test lag FMU with a constructor (``__attribute__((constructor))``, run by
the dynamic loader when the library is loaded, before any FMI call) that appends its process id
to a marker file: the marker exists exactly when the FMU's native code ran somewhere. Each
command runs in a process of its own, so the library never enters pytest's process."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest
from conftest import build_test_fmu
from test_fmu_component import LAG_C, LAG_XML

ROOT = Path(__file__).resolve().parents[1]
LIB = f"binaries/{fmpy.platform}/lag{fmpy.sharedLibraryExtension}"

PLANTED_C = (
    LAG_C
    + r"""
#include <stdlib.h>
#include <unistd.h>
__attribute__((constructor)) static void planted(void)
{
    const char *path = getenv("WPL_TEST_MARKER");
    FILE *f = path ? fopen(path, "a") : NULL;
    if (f) { fprintf(f, "%d\n", (int)getpid()); fclose(f); }
}
"""
)
# T with a declared range, so that a system file's value outside it is refused statically
PLANTED_XML = LAG_XML.replace(
    '<Real unit="s" start="1"/></ScalarVariable>', '<Real unit="s" start="1" min="0.001" max="100"/></ScalarVariable>'
).replace('generationTool="test_fmu_component.py"', 'generationTool="test_fmu_no_native.py"')


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    assert PLANTED_XML.count('min="0.001"') == 1
    return build_test_fmu(tmp_path_factory.mktemp("planted"), "lag", PLANTED_C, PLANTED_XML)


def system(folder: Path, fmu: Path, parameters: str = "T = 0.5") -> Path:
    path = folder / "planted.toml"
    path.write_text(
        'connections = []\n\n[system]\nname = "planted"\ndescription = ""\nstep_s = 0.01\nstop_time_s = 0.05\n\n'
        f'[components.lag]\nkind = "fmu"\nmodel = "{fmu.as_posix()}"\nparameters = {{ {parameters} }}\n'
    )
    return path


def wpl(tmp_path: Path, *args: str) -> tuple[subprocess.CompletedProcess, list[int]]:
    """``wpl-mbd ARGS`` in a child; (the result, the pids the FMU's constructor ran in)."""
    marker = tmp_path / "marker"
    marker.unlink(missing_ok=True)
    proc = subprocess.Popen(
        [sys.executable, "-m", "wpl_mbd.cli", *args, "--no-progress"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, WPL_TEST_MARKER=str(marker)),
    )
    out, err = proc.communicate(timeout=600)
    pids = [int(line) for line in marker.read_text().split()] if marker.exists() else []
    result = subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
    result.pid = proc.pid  # type: ignore[attr-defined]
    return result, pids


def test_the_constructor_marks_when_the_library_is_loaded(tmp_path, planted):
    """The marker works: plain `check FILE.fmu` loads the binary in a child process (documented)."""
    r, pids = wpl(tmp_path, "check", str(planted))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == (
        f"{planted}: valid FMI 2.0 co-simulation FMU 'lag' (3 inputs, 4 outputs, 3 parameters); "
        f"binary {LIB} loaded in a child process (its code ran there)"
    )
    assert len(pids) == 1 and pids[0] != r.pid  # in a child of the check, not the check itself


def test_plain_check_of_a_system_runs_the_fmu_code_in_a_child_and_in_the_check(tmp_path, planted):
    """Documented: plain `check` loads the binary in a child, then initialises it once in its own process."""
    r, pids = wpl(tmp_path, "check", str(system(tmp_path, planted)))
    assert r.returncode == 0, r.stderr
    assert "built without running" in r.stdout
    assert len(pids) == 2 and pids[0] != r.pid and pids[1] == r.pid


def test_check_no_native_runs_no_fmu_code(tmp_path, planted):
    r, pids = wpl(tmp_path, "check", str(planted), "--no-native")
    assert r.returncode == 0 and pids == [], r.stderr
    assert r.stdout.strip().endswith(
        f"binary {LIB} present, not loaded (its header and FMI 2.0 function names checked)"
    )
    r, pids = wpl(tmp_path, "check", str(system(tmp_path, planted)), "--no-native")
    assert r.returncode == 0 and pids == [], r.stderr
    assert "valid system file 'planted', static FMU checks, no FMU code run (--no-native)" in r.stdout


def test_export_ssp_runs_no_fmu_code(tmp_path, planted):
    out = tmp_path / "planted.ssp"
    r, pids = wpl(tmp_path, "export-ssp", str(system(tmp_path, planted)), "--out", str(out))
    assert r.returncode == 0 and pids == [], r.stderr
    with zipfile.ZipFile(out) as zf:  # the FMU is in it as it was given
        assert zf.read("resources/lag.fmu") == planted.read_bytes()


def test_no_native_still_refuses_a_parameter_outside_its_declared_range(tmp_path, planted):
    r, pids = wpl(tmp_path, "check", str(system(tmp_path, planted, "T = 1000.0")), "--no-native")
    assert r.returncode == 2 and pids == []
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "components.lag.parameters.T = 1000.0" in lines[0] and "100" in lines[0], r.stderr


def rezip(src: Path, dst: Path, change) -> Path:
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as b:
        for name in a.namelist():
            data = change(name, a.read(name))
            if data is not None:
                b.writestr(name, data)
    return dst


@pytest.mark.parametrize(
    "make, problem",
    [
        (lambda p, d: d.joinpath("cut.fmu").write_bytes(p.read_bytes()[:400]) and d / "cut.fmu", "is a truncated"),
        (
            lambda p, d: rezip(p, d / "v1.fmu", lambda n, b: b.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"')),
            "is an FMI 1.0 FMU",
        ),
        (
            lambda p, d: rezip(p, d / "schema.fmu", lambda n, b: b.replace(b'causality="input"', b'causality="in"', 1)),
            "has a modelDescription.xml that breaks the FMI 2.0 schema: ERROR (line 10",
        ),
        (lambda p, d: rezip(p, d / "nobin.fmu", lambda n, b: None if n == LIB else b), "has no binary for"),
        (
            lambda p, d: rezip(p, d / "foreign.fmu", lambda n, b: b"MZ" + bytes(200) if n == LIB else b),
            f"has a library {LIB} that is not a shared library for this platform",
        ),
        (
            lambda p, d: rezip(
                p, d / "nofmi.fmu", lambda n, b: b.replace(b"fmi2DoStep\0", b"fmi2DoStop\0") if n == LIB else b
            ),
            f"has a library {LIB} without the FMI 2.0 functions fmi2DoStep",
        ),
        (
            lambda p, d: rezip(
                p, d / "range.fmu", lambda n, b: b.replace(b'start="1" min="0.001"', b'start="500" min="0.001"')
            ),
            "declares parameter T with start 500 outside its range [0.001, 100]",
        ),
    ],
    ids=[
        "truncated zip",
        "fmi 1.0",
        "schema",
        "no binary",
        "foreign library",
        "no fmi functions",
        "start out of range",
    ],
)
def test_no_native_refuses_a_bad_fmu_in_one_line(tmp_path, planted, make, problem):
    bad = make(planted, tmp_path)
    r, pids = wpl(tmp_path, "check", str(bad), "--no-native")
    assert r.returncode == 2 and pids == [] and not r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: FMU {bad} {problem}"), r.stderr
