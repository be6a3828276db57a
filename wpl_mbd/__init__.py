"""wpl-mbd: model-based design for waypoint path learning in physical human-robot interaction.

The Python API (``wpl_mbd.api``, docs/python-api.md) is importable from here: ``wpl_mbd.load``,
``wpl_mbd.run``, ``wpl_mbd.analyze``; it is imported on first use, so ``import wpl_mbd`` stays free.
"""

from .version import __version__

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing
if TYPE_CHECKING:
    from .api import LoadedScenario, LoadedSystem, Result, analyze, load, run

__all__ = ["LoadedScenario", "LoadedSystem", "Result", "__version__", "analyze", "load", "run"]


def __getattr__(name: str):
    if name in __all__:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'wpl_mbd' has no attribute {name!r}")
