"""wpl-mbd: model-based design for waypoint path learning in physical human-robot interaction."""

__version__ = "0.1.0"
