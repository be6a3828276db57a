"""Exchange by position: an optional addition to the component protocol for components the
master knows (FMUs, the DART Sawyer), so that no dict is built per communication point.

The master resolves each such component's connected inputs to a setter once
(``input_setter(names)``) and reads its outputs as one list (``output_values()``, in the order
of ``description.outputs``). The values and their meaning are those of ``set_inputs`` and
``get_outputs``; only the containers differ. Every other component keeps the dicts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence


class ArrayExchange:
    """Mixin of a :class:`~wpl_mbd.components.protocol.Component` that also exchanges by position."""

    def array_exchange(self) -> bool:
        """True when this instance exchanges by position (e.g. an FMU only when its ports are all Real)."""
        return True

    def input_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        """A function ``set(values)`` that does ``set_inputs(dict(zip(names, values)))``; resolved once."""
        raise NotImplementedError

    def output_values(self) -> list:
        """``get_outputs()`` as a new list in the order of ``description.outputs``."""
        raise NotImplementedError
