"""The one place that selects the Mitsuba variant.

Every other module in ``render/`` calls :func:`mitsuba` to get the module with a variant
set. The default is ``llvm_ad_mono`` (CPU, vectorised); ``cuda_ad_mono`` runs on an
NVIDIA GPU. Set it with :func:`use_variant` before the first render, or with the
environment variable ``SUNSTRIP_VARIANT``.
"""

from __future__ import annotations

import glob
import os

DEFAULT_VARIANT = "llvm_ad_mono"
SUPPORTED = ("llvm_ad_mono", "cuda_ad_mono", "scalar_mono")


#: Where Debian's libllvm19 puts its library. Dr.Jit 1.5 aborts ("Cannot select
#: fminimum") with LLVM 15 on any min/max kernel and is too old for LLVM 23.
LLVM_CANDIDATES = ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19*",
                   "/usr/lib/aarch64-linux-gnu/libLLVM.so.19*",
                   "/usr/lib/llvm-19/lib/libLLVM*.so*")


class VariantError(RuntimeError):
    """The requested Mitsuba variant is unknown or cannot start on this machine."""


def pin_llvm() -> str | None:
    """Point Dr.Jit at LLVM 19 (``DRJIT_LIBLLVM_PATH``) unless the user chose one already.

    Returns the library used, or None when none was found (Dr.Jit then searches itself).
    """
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return os.environ["DRJIT_LIBLLVM_PATH"]
    for pattern in LLVM_CANDIDATES:
        found = sorted(glob.glob(pattern))
        if found:
            os.environ["DRJIT_LIBLLVM_PATH"] = found[0]
            return found[0]
    return None


def use_variant(name: str | None = None):
    """Select a Mitsuba variant (once per process unless asked again) and return ``mitsuba``.

    Parameters
    ----------
    name : str, optional
        One of :data:`SUPPORTED`; default ``$SUNSTRIP_VARIANT`` or ``llvm_ad_mono``.
    """
    pin_llvm()
    import mitsuba as mi

    name = name or os.environ.get("SUNSTRIP_VARIANT") or DEFAULT_VARIANT
    if name not in SUPPORTED:
        raise VariantError(f"variant: {name!r} is not one of {', '.join(SUPPORTED)}")
    if mi.variant() != name:
        try:
            mi.set_variant(name)
        except Exception as exc:
            raise VariantError(f"variant: cannot start {name!r} ({exc})") from exc
    return mi


def mitsuba():
    """``mitsuba`` with a variant set (the default one unless chosen before)."""
    import mitsuba as mi

    return mi if mi.variant() is not None else use_variant()


def describe() -> dict[str, str]:
    """The active variant and the Mitsuba and Dr.Jit versions, for provenance."""
    import drjit as dr

    mi = mitsuba()
    return {"variant": mi.variant(), "mitsuba": mi.__version__, "drjit": dr.__version__}
