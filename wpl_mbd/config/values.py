"""Checks of single values from TOML files: typed as written (no conversion), finite, in range.

``check_scalar`` is the one rule for a scalar (scenario keys use the same rules through the
pydantic models of ``config``); ``check_parameter`` applies it to a component parameter of a
system file, typed by the component's declared port; ``check_name`` keeps a name that becomes
a folder under ``results/`` inside it; ``check_identifier`` is the rule for component and port names.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

from ..errors import ConfigError
from .loading import toml_type

KINDS = ("number", "integer", "boolean", "string")
#: Port types (FMI 2.0 names) -> the kind of value a TOML file gives for them.
PORT_KINDS = {
    "Real": "number",
    "Integer": "integer",
    "Enumeration": "integer",
    "Boolean": "boolean",
    "String": "string",
}
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+ -]*")
#: Component and port names (system files): a letter or '_', then letters, digits, '_' or '-' (a TOML bare
#: key, so ``[components.NAME]`` needs no quotes), at most :data:`MAX_IDENTIFIER` characters. They name the
#: recorded columns (``component.port``) and the connections.
IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*")
MAX_IDENTIFIER = 64
IDENTIFIER_RULE = (
    f"a letter or '_', then letters, digits, '_' or '-', at most {MAX_IDENTIFIER} characters"
    " (it names columns component.port of the record)"
)


def check_scalar(
    file: str,
    key: str,
    value: object,
    kind: str = "number",
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    allow_inf_nan: bool = False,
) -> object:
    """``value`` if it is a ``kind`` value (in [low, high]); else a ConfigError naming file, key, value.

    A number is a TOML integer or float (not a boolean or a string); an integer is a TOML
    integer; a boolean is ``true``/``false``; nothing is converted. Floats must be finite unless
    ``allow_inf_nan``.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    got = f"a TOML {toml_type(value)}"
    if kind == "string":
        if not isinstance(value, str):
            raise ConfigError(file, key, value, f"must be a string (in quotes), not {got}")
        return value
    if kind == "boolean":
        if not isinstance(value, bool):
            raise ConfigError(
                file, key, value, f"must be true or false, not {got}; strings and numbers are not converted"
            )
        return value
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or (kind == "integer" and isinstance(value, float))
    ):
        what = "an integer (e.g. 8)" if kind == "integer" else "a number (e.g. 0.01 or 200)"
        rest = "strings, booleans and floats" if kind == "integer" else "strings and booleans"
        raise ConfigError(file, key, value, f"must be {what}, not {got}; {rest} are not converted")
    if isinstance(value, float) and not math.isfinite(value) and not allow_inf_nan:
        raise ConfigError(file, key, value, "must be a finite number (inf and nan are not allowed here)")
    bad_low = low is not None and (value <= low if low_open else value < low)
    bad_high = high is not None and (value >= high if high_open else value > high)
    if bad_low or bad_high:
        lo = "(" if low_open else "["
        hi = ")" if high_open else "]"
        rng = f"{lo}{'-inf' if low is None else f'{low:g}'}, {'inf' if high is None else f'{high:g}'}{hi}"
        raise ConfigError(file, key, value, f"must be in {rng}")
    return value


def port_kind(port) -> str | None:
    """The kind of value a parameter port takes: a string or boolean start value says so, else its FMI type.

    (``Port.type`` defaults to "Real", so a Python model's string parameter is known by its start.)
    """
    start = getattr(port, "start", None)
    if isinstance(start, str):
        return "string"
    if isinstance(start, bool):
        return "boolean"
    declared = getattr(port, "type", None)
    if isinstance(declared, str) and declared in PORT_KINDS and (start is not None or declared != "Real"):
        return PORT_KINDS[declared]
    return "any" if start is None else None  # no start and the default type: the component decides


def check_parameter(file: str, key: str, value: object, port=None, type_: str | None = None) -> object:
    """A component parameter from a system file, checked against its declared type.

    ``type_`` (an FMI type name) or the ``port``'s type decides; a port of unknown type whose
    start value is a number takes a number or a boolean (the component decides on the boolean),
    never a string; a port without a start value or type takes any finite scalar (its component
    checks it).
    """
    kind = PORT_KINDS.get(type_) if type_ is not None else (port_kind(port) if port is not None else None)
    if kind == "any":
        return check_value_type(file, key, value)
    if kind is None:
        if isinstance(value, str):
            return check_scalar(file, key, value, "number")  # refused: a number, not a string
        return check_value_type(file, key, value)
    return check_scalar(file, key, value, kind)


def check_value_type(file: str, key: str, value: object) -> object:
    """A parameter value as a system file may hold one: a finite number, a boolean or a string."""
    if isinstance(value, (list, tuple, dict)) or not isinstance(value, (bool, int, float, str)):
        raise ConfigError(file, key, value, f"must be a number, a boolean or a string, not a TOML {toml_type(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(file, key, value, "must be a finite number (inf and nan are not allowed here)")
    return value


def check_name(value: str) -> str:
    """A name that becomes a folder (``results/<name>``): no path separator, no '..', no leading '.'."""
    if not _NAME.fullmatch(value) or ".." in value:
        raise ValueError(
            "must be a plain name (letters, digits, spaces, '-', '_', '.', '+'; no path separator, "
            "no '..', not starting with '.' or '-'): it names the output folder results/<name>"
        )
    return value


def check_identifier(what: str, value: str, shown: str | None = None) -> str:
    """``value`` if it is a component or port name by :data:`IDENTIFIER`, else a ValueError naming ``what``
    and ``shown`` (default ``value``: e.g. the name as written, with its ``{axis}``)."""
    if not isinstance(value, str) or not IDENTIFIER.fullmatch(value) or len(value) > MAX_IDENTIFIER:
        long = f" ({len(value)} characters)" if isinstance(value, str) and len(value) > MAX_IDENTIFIER else ""
        raise ValueError(f"{what} {value if shown is None else shown!r}{long} is not a name: {IDENTIFIER_RULE}")
    return value


def check_parameters(
    file: str, where: str, given: Mapping[str, object], ports, types: dict[str, str] | None = None
) -> None:
    """:func:`check_parameter` for each of ``given`` that is one of ``ports`` (key ``<where>.<name>``).

    ``types``: FMI type names by parameter name (an FMU's model description), where known.
    """
    declared = {p.name: p for p in ports}
    for key, value in given.items():
        if key in declared:
            check_parameter(file, f"{where}.{key}", value, declared[key], (types or {}).get(key))


def ordered_interval(value):
    """An interval [lo, hi] with 0 < lo <= hi (None passes); a ValueError for pydantic otherwise."""
    if value is not None and not 0 < value[0] <= value[1]:
        raise ValueError(f"must be [lo, hi] with 0 < lo <= hi, got {list(value)}")
    return value
