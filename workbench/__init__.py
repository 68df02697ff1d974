"""Damper workbench: application layer (CLI, GUI, acquisition, vehicle simulator)."""
from sessions.version import __version__

__all__ = ["__version__"]
