"""The package version (``wpl_mbd.__version__``), importable by every layer without the package's API."""

__version__ = "0.1.0"
