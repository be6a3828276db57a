"""Property: a mutated scenario or system file either validates or gets exit code 2 and one line naming file and key.

Mutations: a value replaced by another type (string of it, boolean, array, table), NaN, +-inf,
zero, a negative, a huge number; a key removed; an unknown key added; a table renamed; the
whole file replaced by garbage bytes or cut short. The CLI runs in-process (``wpl-mbd check``:
validate and build, no step) with a fixed derandomized search; a few real subprocesses check
the same for ``simulate``.
"""

import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import pace_for
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wpl_mbd.cli import main
from wpl_mbd.config import models_dir

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = tomllib.loads((models_dir() / "paper-sim.toml").read_text())
PYTHON_SYSTEM = tomllib.loads((models_dir() / "systems" / "paper-sim-python.toml").read_text())
PYTHON_SYSTEM["system"]["scenario"] = (models_dir() / "paper-sim.toml").as_posix()
FMU_SYSTEM = tomllib.loads((models_dir() / "systems" / "human-sensor-fmu.toml").read_text())
BASES = {"scenario": SCENARIO, "python-system": PYTHON_SYSTEM, "fmu-system": FMU_SYSTEM}
PROPERTY = settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


# ------------------------------------------------------------------ a small TOML writer (tomllib only reads)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def _key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else _value(k)


def dumps(data: dict) -> str:
    """TOML for ``data``: scalars first, then [tables], [[arrays of tables]]; nested dicts become sub-tables."""
    lines: list[str] = []

    def table(d: dict, path: list[str]) -> None:
        subs = []
        for k, v in d.items():
            if isinstance(v, dict) and path is not None and v and not (len(path) >= 2 and path[0] == "components"):
                subs.append((k, v))
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                subs.append((k, v))
            else:
                lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in subs:
            name = ".".join(_key(p) for p in [*path, k])
            if isinstance(v, list):
                for item in v:
                    lines.append(f"\n[[{name}]]")
                    table(item, [*path, k])
            else:
                lines.append(f"\n[{name}]")
                table(v, [*path, k])

    table(data, [])
    return "\n".join(lines) + "\n"


def test_the_writer_round_trips_every_base_file():
    for base in BASES.values():
        assert tomllib.loads(dumps(base)) == base


# ------------------------------------------------------------------ mutations


def _paths(d, prefix=()):
    """Every (path, value) below ``d``: dict keys and list indices."""
    items = d.items() if isinstance(d, dict) else enumerate(d)
    for k, v in items:
        yield (*prefix, k), v
        if isinstance(v, (dict, list)):
            yield from _paths(v, (*prefix, k))


def _replacements(value):
    out = [
        str(value),
        True,
        False,
        float("nan"),
        float("inf"),
        -float("inf"),
        0,
        -1,
        1e300,
        [value],
        {"x": 1},
        "",
        "{axs}",
    ]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        out += [-abs(value) - 1, value * 1e12, float(value) if isinstance(value, int) else int(value)]
    return out


@st.composite
def mutations(draw):
    """(base name, TOML bytes, the key path changed or None for a whole-file change)."""
    name = draw(st.sampled_from(sorted(BASES)))
    data = tomllib.loads(dumps(BASES[name]))  # a deep copy
    kind = draw(
        st.sampled_from(["replace", "replace", "replace", "delete", "unknown", "rename-table", "garbage", "truncate"])
    )
    if kind == "garbage":
        return name, draw(st.binary(min_size=0, max_size=64)), None
    text = dumps(data)
    if kind == "truncate":
        return name, text.encode()[: draw(st.integers(0, len(text) - 1))], None
    paths = [p for p, _ in _paths(data)]
    path = draw(st.sampled_from(paths))
    parent = data
    for part in path[:-1]:
        parent = parent[part]
    leaf = path[-1]
    if kind == "replace":
        parent[leaf] = draw(st.sampled_from(_replacements(parent[leaf])))
    elif kind == "delete":
        if isinstance(parent, list):
            parent.pop(leaf)
        else:
            del parent[leaf]
    elif kind == "unknown":
        target = parent[leaf] if isinstance(parent[leaf], dict) else parent
        if not isinstance(target, dict):
            return name, text.encode(), None
        target[draw(st.sampled_from(["colour", "step", "stiffnes_N_per_m", "x"]))] = 1.0
    else:  # rename a top-level table
        top = path[0]
        if not isinstance(data.get(top), dict):
            return name, text.encode(), None
        data = {
            (draw(st.sampled_from(["sytem", "scenarios", "path2", "Components"])) if k == top else k): v
            for k, v in data.items()
        }
        return name, dumps(data).encode(), (top,)
    return name, dumps(data).encode(), path


def _one_line_error(path: Path, key_path, code: int, err: str) -> None:
    assert code == 2, err
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    if key_path is None:
        assert str(path) in err, err
        return
    # the file that holds the error, and the key: its dotted path, or its name or its section for cross-key checks
    names = [str(p) for p in key_path if not isinstance(p, int)]
    assert str(path) in err or "component '" in err, err
    assert any(n in err for n in names) or "connection" in err or "required input" in err, err


@PROPERTY
@given(case=mutations())
def test_mutated_files_validate_or_fail_in_one_line(tmp_path_factory, capsys, case):
    name, content, key_path = case
    d = tmp_path_factory.mktemp("mut")
    path = d / f"{name}.toml"
    path.write_bytes(content)
    try:
        code = main(["check", str(path)])
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    if code == 0:
        assert "valid" in out and err == "", (out, err)
        return
    _one_line_error(path, key_path, code, err)


# ------------------------------------------------------------------ real processes


def _cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "wpl_mbd.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=600 * pace_for(__name__),  # a bound of the measured pace (about 300 s when idle)
    )


@pytest.mark.parametrize(
    "change,key",
    [
        (lambda s: s.replace("iterations = 8", "iterations = true"), "scenario.iterations = True"),
        (lambda s: s.replace("threshold_N = 1.0 ", "threshold_N = inf "), "learning.threshold_N = inf"),
        (lambda s: "\x00\xff garbage", "<file>"),
    ],
)
def test_simulate_in_a_real_process_fails_in_one_line(tmp_path, change, key):
    path = tmp_path / "s.toml"
    text = change((models_dir() / "paper-sim.toml").read_text())
    path.write_bytes(text.encode("latin-1") if "\xff" in text else text.encode())
    proc = _cli("simulate", str(path), "--method", "none", "--out", str(tmp_path / "out"), "--no-progress")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith(f"error: {path}: ")
    assert (key in proc.stderr) if key != "<file>" else "not UTF-8 text: byte 0xff at line 1 (offset 1)" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_a_valid_tiny_run_in_a_real_process(tmp_path):
    text = (
        (models_dir() / "systems" / "human-sensor-fmu.toml")
        .read_text()
        .replace("stop_time_s = 10.0", "stop_time_s = 0.02")
    )
    path = tmp_path / "tiny.toml"
    path.write_text(text)
    proc = _cli("simulate", str(path), "--out", str(tmp_path / "out"), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("20 steps of 0.001 s; signals written to")
    rows = (tmp_path / "out" / "timeseries.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 21  # header, t = 0 .. 0.02 s
