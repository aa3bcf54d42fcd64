"""sunstrip: a physically based simulator of linear-CCD sun sensors (command-line shell).

``sunstrip.open_dataset(DIR)`` opens a run directory as a lazy ``xarray.Dataset`` (see
:mod:`sunstrip.datasets`); it is loaded on first use, so the CLI starts light.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("sunstrip")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = ["__version__", "open_dataset"]


def __getattr__(name: str):
    if name == "open_dataset":
        from sunstrip.datasets.view import open_dataset

        return open_dataset
    raise AttributeError(f"module 'sunstrip' has no attribute {name!r}")
