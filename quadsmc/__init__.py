"""quadsmc: robust adaptive sliding-mode control of quadrotors."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("quadsmc")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0+unknown"

from .vehicles import *  # noqa: F401,F403
