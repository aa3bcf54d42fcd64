"""The ``export`` job: an exposed run directory to netCDF, FITS or a Pyxel bundle.

The output is refused before any work when it exists, or would go into a run directory
(:func:`sunstrip.datasets.guard_outputs`: an export is not one of a dataset's own files,
which ``render --force`` and ``expose`` keep current); it is written to a hidden
temporary beside it and renamed into place whole (a bundle: a directory).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from sunstrip.datasets import Dataset, DatasetError, guard_outputs
from sunstrip.datasets.files import (
    fsync_directory,
    fsync_path,
    fsync_tree,
    remove_path,
    remove_stale_temps,
    temp_path,
    write_durable,
    write_failure,
)

FORMATS = ("netcdf", "fits", "pyxel")


def run_export(run: Path, fmt: str, out: Path, *, seed: int = 0) -> dict:
    """Export ``run`` (exposed) as ``fmt`` to ``out``; returns what was written.

    Raises
    ------
    DatasetError
        ``fmt`` unknown, ``out`` existing or inside a run directory, ``run`` missing, not
        a run directory or not exposed, a chunk damaged; a write that fails (one line
        naming ``out``; nothing left behind).
    """
    from sunstrip.export.grid import read_grid

    if fmt not in FORMATS:
        raise DatasetError(f"--format: {fmt!r} is not one of {', '.join(FORMATS)}")
    out = Path(out)
    if os.path.lexists(out):
        raise DatasetError(f"--out: {out} exists; give a new path (nothing is replaced)")
    if not out.parent.is_dir():
        raise DatasetError(f"--out: {out}: its directory {out.parent} does not exist")
    guard_outputs([out])
    when = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    with Dataset.open(run, job="export") as ds:  # held: no render or expose meanwhile
        exposure = ds.exposure()
        if exposure is None:
            raise DatasetError(f"{run}: not exposed (the exports hold DN); run "
                               f"`sunstrip expose {run}` first")
        grid = read_grid(ds.manifest, ds.frames(), exposure)
    remove_stale_temps(out.parent, out.name)
    tmp = temp_path(out)
    try:
        files = _WRITERS[fmt](grid, tmp, when, seed)
        os.replace(tmp, out)
        fsync_directory(out.parent)
    except OSError as exc:
        raise write_failure(out, exc) from exc
    finally:
        remove_path(tmp)
    return {"format": fmt, "out": str(out), "files": files, "channels": grid.channels,
            "shape": list(grid.dn.shape)}


def _netcdf(grid, tmp: Path, when: str, seed: int) -> list[str]:
    from sunstrip.export.grid import to_xarray

    to_xarray(grid, when).to_netcdf(tmp, engine="h5netcdf", format="NETCDF4",
                                    encoding={"dn": {"zlib": True}, "flags": {"zlib": True}})
    fsync_path(tmp)
    return [tmp.name]


def _fits(grid, tmp: Path, when: str, seed: int) -> list[str]:
    from sunstrip.export.fits import hdu_list

    hdus = hdu_list(grid, when)
    hdus.writeto(tmp, output_verify="exception")
    fsync_path(tmp)
    return [hdu.name for hdu in hdus]


def _pyxel(grid, tmp: Path, when: str, seed: int) -> list[str]:
    from sunstrip.export.pyxel import bundle_files

    files = bundle_files(grid, seed)
    tmp.mkdir()
    for name, data in files.items():
        write_durable(tmp / name, data)
    fsync_tree(tmp)
    return sorted(files)


_WRITERS = {"netcdf": _netcdf, "fits": _fits, "pyxel": _pyxel}
