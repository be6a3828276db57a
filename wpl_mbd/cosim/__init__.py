"""Co-simulation: systems of components, connection checks, ordering, the master, the recorder."""

from .graph import Connection, System
from .master import Master
from .recorder import Recorder
from .text_recorder import TextRecorder

__all__ = ["Connection", "Master", "Recorder", "System", "TextRecorder"]
