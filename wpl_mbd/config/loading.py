"""TOML loading with errors that name the file, the key, the value and what is allowed.

Values are taken as written: no string, boolean or float is converted into a number, boolean
or integer (``"0.01"``, ``true`` and ``8.0`` are refused where a number, a boolean or an
integer is expected; a TOML integer is a valid float). Floats must be finite unless a field
says otherwise (``Field(allow_inf_nan=True)``).

Files are UTF-8 (TOML 1.0); a UTF-8 byte order mark at the start, which Windows editors often
write, is skipped. Arrays, inline tables and table headers nest at most :data:`MAX_NESTING`
levels deep. An unknown key or table is named with the closest allowed one, if any (``[planer]``:
did you mean ``[planner]``?).
"""

from __future__ import annotations

import difflib
import json
import re
import tomllib
import typing
from pathlib import Path
from typing import Annotated, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError
from pydantic import Strict as StrictType

from ..errors import ConfigError

M = TypeVar("M", bound=BaseModel)

#: The deepest nesting of arrays and inline tables (and table headers) a TOML file may have.
MAX_NESTING = 100
_BOM = "\ufeff"
#: The tokens of the nesting count: strings (multi-line ones first) and comments, whose brackets do
#: not count, the brackets, and runs of anything else.
_TOKENS = re.compile(
    r'"""(?:[^\\]|\\.)*?"""(?!")'  # multi-line basic string (it may end in up to 5 quotes)
    r"|'''.*?'''(?!')"  # multi-line literal string
    r'|"(?:[^"\\\n]|\\.)*"'  # basic string
    r"|'[^'\n]*'"  # literal string
    r"|#[^\n]*"  # comment
    r"|[\[\]{}]"
    r"|[^\"'#\[\]{}]+|.",
    re.S,
)
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")

#: Strict leaf types for the items of arrays (``Annotated[tuple[Float, ...], Array]``).
Float = Annotated[float, StrictType()]
Str = Annotated[str, StrictType()]
#: A tuple written as a TOML array (a list): the array is accepted, its items keep their strict types.
Array = Field(strict=False)


class Strict(BaseModel):
    """Base of every config section: unknown keys are errors, values are typed as written and immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def toml_type(value: object) -> str:
    """The TOML name of a parsed value's type (for messages)."""
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        return "array"
    if isinstance(value, dict):
        return "table"
    return type(value).__name__


def read_text(path: Path, what: str = "file") -> str:
    """The UTF-8 text of ``path``; a missing file, a directory or bytes that are not UTF-8 are ConfigErrors."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(str(path), "<file>", None, f"is a directory; expected a {what}")
    if not path.is_file():
        raise ConfigError(str(path), "<file>", None, f"no such {what}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(str(path), "<file>", None, f"cannot read the {what}: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8").removeprefix(_BOM)  # a byte order mark (Windows editors) is not content
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(
            str(path),
            "<file>",
            None,
            f"not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line} "
            f"(offset {exc.start}); save the {what} as UTF-8",
        ) from None


def nesting(text: str) -> tuple[int, int]:
    """(deepest nesting of brackets [ ] and braces { } outside strings and comments, its line) of TOML text."""
    if text.count("[") + text.count("{") <= MAX_NESTING:  # cannot be deeper: no scan
        return 0, 0
    depth = deepest = line = lines = 0
    for token in _TOKENS.finditer(text):
        t = token.group()
        if t in ("[", "{"):
            depth += 1
            if depth > deepest:
                deepest, line = depth, lines
        elif t in ("]", "}"):
            depth = max(depth - 1, 0)
        lines += t.count("\n")
    return deepest, line + 1


def _too_deep(path: Path, depth: int | None, line: int) -> ConfigError:
    where = f" {depth} levels deep at line {line}" if depth else f" more than {MAX_NESTING} levels deep"
    return ConfigError(
        str(path),
        "<syntax>",
        None,
        f"nests arrays or tables{where}; at most {MAX_NESTING} levels are allowed",
    )


def read_toml(path: Path, what: str = "TOML file") -> dict:
    """The parsed TOML of ``path`` (see :func:`read_text` for the file errors; at most :data:`MAX_NESTING` levels)."""
    text = read_text(path, what)
    depth, line = nesting(text)
    if depth > MAX_NESTING:
        raise _too_deep(path, depth, line)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "<syntax>", None, f"not valid TOML: {exc}") from None
    except RecursionError:  # deeper than the scan saw (it should not be): the same line
        raise _too_deep(path, None, 0) from None


def _model_of(annotation) -> type[BaseModel] | None:
    """The config section a field holds: the model itself, or the value model of a dict/list/union of them."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is Annotated:
        return _model_of(args[0])
    if origin in (dict, list):
        return _model_of(args[-1])
    return next((m for m in map(_model_of, args) if m is not None), None)


def _section_model(model: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The model of the section at ``loc`` (dict keys and list indices are passed through)."""
    container = False
    for part in loc:
        if container:
            container = False
            continue
        field = model.model_fields.get(part) if isinstance(part, str) else None
        if field is None:
            return None
        sub = _model_of(field.annotation)
        if sub is None:
            return None
        container = typing.get_origin(field.annotation) in (dict, list)
        model = sub
    return None if container else model


def _type_message(kind: str, value: object) -> str | None:
    got = f"a TOML {toml_type(value)}"
    if kind in ("float_type", "float_parsing"):
        return f"must be a number (e.g. 0.01 or 200), not {got}; strings and booleans are not converted"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"must be an integer (e.g. 8), not {got}; strings, booleans and floats are not converted"
    if kind in ("bool_type", "bool_parsing"):
        return f"must be true or false, not {got}; strings and numbers are not converted"
    if kind in ("string_type",):
        return f"must be a string (in quotes), not {got}"
    if kind in ("tuple_type", "list_type"):
        return f"must be an array [...], not {got}"
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return f"must be a table, not {got}"
    if kind == "finite_number":
        return "must be a finite number (inf and nan are not allowed here)"
    return None


def did_you_mean(word: str, choices, show=str) -> str:
    """``"; did you mean X?"`` for the closest of ``choices`` to ``word`` (difflib), X = ``show(match)``, or ""
    when none is close."""
    close = difflib.get_close_matches(word, [c for c in choices if c != word], n=1, cutoff=0.6)
    return f"; did you mean {show(close[0])}?" if close else ""


def dotted(path) -> str:
    """A key path as written in TOML: ``a.b."c,d".0`` (a part that is not a bare key is quoted)."""
    return ".".join(str(p) if not isinstance(p, str) or _BARE_KEY.fullmatch(p) else json.dumps(p) for p in path)


def _data_path(data: dict, loc: tuple) -> tuple[tuple, object]:
    """``loc``'s path in ``data`` without the tags pydantic adds for union members (``bool``, ``tuple[...]``),
    and the value there (None where there is none: a missing key)."""
    path: list = []
    node: object = data
    for i, part in enumerate(loc):
        if isinstance(node, dict) and isinstance(part, str) and part in node:
            node = node[part]
        elif isinstance(node, (list, tuple)) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        elif isinstance(node, dict) and i == len(loc) - 1:  # a missing key
            node = None
        else:
            continue  # a union member's tag
        path.append(part)
    return tuple(path), node


def _primary(errors: list, data: dict) -> dict:
    """The error to report: the first, unless an unknown key is a misspelling of a missing one (then that
    unknown key), and of a union's errors for one value the non-finite one (nan is not 'not a boolean')."""
    missing = {tuple(e["loc"]) for e in errors if e["type"] == "missing"}
    for e in errors:
        loc = tuple(e["loc"])
        if e["type"] == "extra_forbidden" and loc and isinstance(loc[-1], str):
            siblings = [m[-1] for m in missing if m[:-1] == loc[:-1] and isinstance(m[-1], str)]
            if difflib.get_close_matches(loc[-1], siblings, n=1, cutoff=0.6):
                return e
    first = errors[0]
    path = _data_path(data, tuple(first["loc"]))[0]
    same = [e for e in errors if _data_path(data, tuple(e["loc"]))[0] == path]
    return next((e for e in same if e["type"] == "finite_number"), first)


def validate(model: type[M], data: dict, file: str) -> M:
    """``model`` from ``data``; the first problem becomes a ConfigError."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = _primary(exc.errors(include_url=False), data)
        raw = tuple(p for p in err["loc"] if p != "__root__")
        loc, found = _data_path(data, raw)
        key = dotted(loc) or "<top level>"
        kind, msg = err["type"], err["msg"]
        if kind == "missing":
            raise ConfigError(file, key, None, "missing: this key is required (every parameter is explicit)") from None
        if kind == "extra_forbidden":
            section = _section_model(model, raw[:-1])
            allowed = sorted(f.alias or n for n, f in section.model_fields.items()) if section else []
            word = str(loc[-1]) if loc else ""
            value = err.get("input")
            if isinstance(value, dict) or (
                isinstance(value, list) and value and all(isinstance(v, dict) for v in value)
            ):  # a table or an array of tables: named as its header
                left, right = ("[", "]") if isinstance(value, dict) else ("[[", "]]")
                hint = did_you_mean(word, allowed, lambda m: f"{left}{dotted([*loc[:-1], m])}{right}")
                raise ConfigError(
                    file, f"{left}{key}{right}", None, f"unknown table; allowed here: {allowed}{hint}"
                ) from None
            hint = did_you_mean(word, allowed)
            raise ConfigError(file, key, value, f"unknown key; allowed keys here: {allowed}{hint}") from None
        value = found if loc else err.get("input")
        if value is None and loc:
            value = err.get("input")
        if isinstance(value, dict) and kind == "value_error":  # a check across a section's keys: the message names them
            value = None
        text = _type_message(kind, value) or msg.removeprefix("Value error, ")
        ctx = err.get("ctx") or {}
        if kind in ("too_short", "too_long") and "actual_length" in ctx:
            bound = f"at least {ctx['min_length']}" if kind == "too_short" else f"at most {ctx['max_length']}"
            text = f"has {ctx['actual_length']} items; it must have {bound}"
        raise ConfigError(file, key, value, text) from None
