"""visclab: data collection, episode logging and datasets for a robot viscosity lab."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("visclab")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
