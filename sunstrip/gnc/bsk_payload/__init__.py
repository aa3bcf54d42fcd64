"""The ``FineSunSensorMsg`` Basilisk extension message: its payload header, CMake project
and build script (``build.py``, run by ``tools/setup.sh``). The built package,
``sunstrip_fss_messaging``, is installed into site-packages; :mod:`sunstrip.gnc.basilisk`
imports it from there, and falls back (no ``fssOutMsg``) where it was not built."""
