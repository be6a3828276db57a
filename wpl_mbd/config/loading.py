"""TOML loading with errors that name the file, the key, the value and what is allowed.

Values are taken as written: no string, boolean or float is converted into a number, boolean
or integer (``"0.01"``, ``true`` and ``8.0`` are refused where a number, a boolean or an
integer is expected; a TOML integer is a valid float). Floats must be finite unless a field
says otherwise (``Field(allow_inf_nan=True)``).
"""

from __future__ import annotations

import tomllib
import typing
from pathlib import Path
from typing import Annotated, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError
from pydantic import Strict as StrictType

from ..errors import ConfigError

M = TypeVar("M", bound=BaseModel)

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
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(
            str(path),
            "<file>",
            None,
            f"not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line} "
            f"(offset {exc.start}); save the {what} as UTF-8",
        ) from None


def read_toml(path: Path, what: str = "TOML file") -> dict:
    """The parsed TOML of ``path`` (see :func:`read_text` for the file errors)."""
    text = read_text(path, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "<syntax>", None, f"not valid TOML: {exc}") from None


def _lookup(data: dict, loc: tuple):
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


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


def validate(model: type[M], data: dict, file: str) -> M:
    """``model`` from ``data``; the first problem becomes a ConfigError."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        loc = tuple(p for p in err["loc"] if p != "__root__")
        key = ".".join(str(p) for p in loc) or "<top level>"
        kind, msg = err["type"], err["msg"]
        if kind == "missing":
            raise ConfigError(file, key, None, "missing: this key is required (every parameter is explicit)") from None
        if kind == "extra_forbidden":
            section = _section_model(model, loc[:-1])
            allowed = sorted(f.alias or n for n, f in section.model_fields.items()) if section else []
            raise ConfigError(file, key, err.get("input"), f"unknown key; allowed keys here: {allowed}") from None
        value = _lookup(data, loc) if loc else err.get("input")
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
