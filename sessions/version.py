"""The software version recorded in sessions and fit files (defined once, below every layer)."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("damper-workbench")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+source"
