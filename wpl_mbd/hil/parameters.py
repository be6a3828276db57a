"""The hil components' parameter check: one rule for the FT 300 and the Sawyer."""

from __future__ import annotations

from collections.abc import Mapping

from ..config.values import check_scalar
from ..errors import ConfigError


def checked_parameters(
    given: Mapping[str, object],
    defaults: Mapping[str, object],
    units: Mapping[str, str],
    bounds: Mapping[str, tuple],
    file: str,
    where: str,
) -> dict:
    """``defaults`` with the ``given`` values in their place, each checked before use.

    A name not in ``defaults`` is refused; a string parameter (string default) takes a non-empty
    string, a boolean one true or false, a number one a finite number (no strings, booleans, inf
    or nan: ``config.values.check_scalar``) within ``bounds[name] = (low, high, low_open)``."""
    out = dict(defaults)
    for key, value in given.items():
        ref = f"{where}.{key}"
        if key not in defaults:
            raise ConfigError(file, ref, value, f"unknown parameter; allowed: {sorted(defaults)}")
        default = defaults[key]
        if isinstance(default, str):
            if not (isinstance(value, str) and value):
                raise ConfigError(file, ref, value, "must be a non-empty string")
        elif isinstance(default, bool):
            check_scalar(file, ref, value, "boolean")
        else:
            low, high, low_open = bounds[key]
            try:
                check_scalar(file, ref, value, "number", low=low, high=high, low_open=low_open)
            except ConfigError as exc:
                unit = units.get(key, "1")
                ranged = unit != "1" and exc.allowed.startswith("must be in")
                raise ConfigError(file, ref, value, exc.allowed + (f" {unit}" if ranged else "")) from None
        out[key] = value
    return out
