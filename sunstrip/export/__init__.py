"""``sunstrip export``: an exposed run directory in the field's formats.

:mod:`~sunstrip.export.grid` lays the dataset out as CF-1.10 arrays over the stage grid as
it is, (channel, cross, stage, realization, pixel); :mod:`~sunstrip.export.fits` writes
them as FITS, :mod:`~sunstrip.export.pyxel` as a Pyxel bundle (a detector YAML and the
noise-free frames in photons); :mod:`~sunstrip.export.job` runs an export. The formats and
the Pyxel mapping: docs/datasets.md.
"""
