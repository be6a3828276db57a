"""TOML loading with errors that name the file, the key, the value and what is allowed."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from ..errors import ConfigError

M = TypeVar("M", bound=BaseModel)


class Strict(BaseModel):
    """Base of every config section: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


def read_toml(path: Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(str(path), "<file>", str(path), "no such file")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "<syntax>", None, f"not valid TOML: {exc}") from exc


def _lookup(data: dict, loc: tuple):
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _section_model(model: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    for part in loc:
        field = model.model_fields.get(part) if isinstance(part, str) else None
        if field is None or not (isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel)):
            return None
        model = field.annotation
    return model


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
            allowed = sorted(section.model_fields) if section else []
            raise ConfigError(file, key, err.get("input"), f"unknown key; allowed keys here: {allowed}") from None
        value = _lookup(data, loc) if loc else err.get("input")
        raise ConfigError(file, key, value, msg.removeprefix("Value error, ")) from None
