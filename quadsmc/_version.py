"""The installed version of quadsmc (a foundation module: every layer may import it)."""

from importlib.metadata import PackageNotFoundError, version as _version

__all__ = ["__version__"]

try:
    __version__ = _version("quadsmc")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0+unknown"
