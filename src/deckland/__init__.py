"""deckland: land a multirotor on a moving vehicle by image-based visual servoing."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("deckland")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
