"""Damper workbench: application layer (CLI, GUI, acquisition, vehicle simulator)."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("damper-workbench")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+source"
