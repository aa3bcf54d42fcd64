"""sunstrip: a physically based simulator of linear-CCD sun sensors (command-line shell)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("sunstrip")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
