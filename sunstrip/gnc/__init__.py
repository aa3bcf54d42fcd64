"""The sensor as an attitude-control engineer flies it: an error model and its users.

:mod:`~sunstrip.gnc.model` is the model file (JSON, with its JSON Schema),
:mod:`~sunstrip.gnc.build` makes its tables from a dataset's calibrated errors,
:class:`SunSensorModel` draws measurements from it, :mod:`~sunstrip.gnc.fortytwo` writes
NASA 42's fine sun sensor block, and :mod:`sunstrip.gnc.basilisk` (the ``[gnc]`` extra,
imported only when used) is a Basilisk module. Nothing here imports the jobs or the CLI.
"""

from sunstrip.gnc.model import FORMAT, ErrorModel, load_model, parse_model
from sunstrip.gnc.sensor import (
    NOT_MEASURED,
    OUTSIDE_TABLE,
    PARTIAL_SUN,
    Measurement,
    OutputStage,
    SunSensorModel,
    dcm_from_euler,
)

__all__ = ["FORMAT", "NOT_MEASURED", "OUTSIDE_TABLE", "PARTIAL_SUN", "ErrorModel", "Measurement",
           "OutputStage", "SunSensorModel", "dcm_from_euler", "load_model", "parse_model"]
