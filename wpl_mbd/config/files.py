"""Telling scenario files and system files apart by their content, with messages that say why.

A scenario file has a ``[scenario]`` table, a system file a ``[system]`` table (see
``config.scenario`` and ``config.system_file``); the file name does not decide.
"""

from __future__ import annotations

import difflib
from pathlib import Path

from ..errors import ConfigError
from .loading import read_toml, toml_type

TABLES = {"scenario": "[scenario]", "system": "[system]"}
WHAT = {
    "scenario": "a scenario file ([scenario], [path], [waypoints], ...)",
    "system": "a system file ([system], [components.*], [[connections]])",
}


def kind_of(data: dict) -> str | None:
    """'system', 'scenario' or None, from the top-level tables of parsed TOML."""
    if isinstance(data.get("system"), dict):
        return "system"
    if isinstance(data.get("scenario"), dict):
        return "scenario"
    return None


def _looks_like(data: dict) -> str:
    if not data:
        return "is empty"
    keys = list(data)
    for key in TABLES:
        if key in data:
            return f"has {key} = {data[key]!r}, a TOML {toml_type(data[key])}, where a {TABLES[key]} table belongs"
    hint = ""
    for key in keys:
        close = difflib.get_close_matches(key, list(TABLES), n=1, cutoff=0.6)
        if close and key not in TABLES:
            hint = f" (did you mean [{close[0]}] for [{key}]?)"
            break
    return f"has no [scenario] or [system] table: its top-level keys are {keys}{hint}"


def kind_error(path: Path, data: dict, expected: tuple[str, ...]) -> ConfigError:
    """The error for a file of the wrong kind: what it looks like and what was expected."""
    want = " or ".join(WHAT[k] for k in expected)
    found = kind_of(data)
    if found is not None:
        looks = f"is {WHAT[found].split(' (')[0]} (it has a {TABLES[found]} table)"
        if found == "system" and "scenario" in expected:
            looks += "; run a system file with `wpl-mbd simulate`"
    else:
        looks = _looks_like(data)
    return ConfigError(str(path), "<file>", None, f"{looks}; expected {want}")


def read_kind(path: str | Path, *expected: str) -> dict:
    """The parsed TOML of ``path`` if it is a file of one of the ``expected`` kinds, else a ConfigError."""
    path = Path(path)
    data = read_toml(path, "TOML file")
    if kind_of(data) not in expected:
        raise kind_error(path, data, expected)
    return data


def file_kind(path: str | Path, *expected: str) -> str:
    """The kind of the TOML file ``path`` (one of ``expected``); a ConfigError for anything else."""
    kind = kind_of(read_kind(path, *expected))
    assert kind is not None  # read_kind checked that it is one of ``expected``
    return kind


def peek_kind(path: str | Path) -> str | None:
    """The kind of ``path`` if it is a readable TOML file, else None (no error)."""
    try:
        return kind_of(read_toml(Path(path)))
    except ConfigError:
        return None
