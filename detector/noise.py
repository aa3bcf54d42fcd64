"""Temporal noise streams: reproducible, independent per frame and realization.

A ``SeedSequence`` per frame costs ~12-20 us to build on the 2-core machine, which alone
caps a pipeline at < 1e5 strips/s. Frames are therefore grouped in fixed blocks of
:data:`FRAME_BLOCK` consecutive frames: block b, realization r draws its normals from
``Generator(SFC64(SeedSequence(noise_seed, (2, b, r))))``, always a full block's worth,
frame f taking row f mod FRAME_BLOCK. Every frame's noise is thus a pure function of
(noise_seed, frame, realization), whatever chunks the data are processed in; frames are
independent (disjoint stretches of one stream, or different streams), and a different
realization index gives a different stream.
"""

from __future__ import annotations

import numpy as np

from detector.model import Conversion, digitise, noise_sigma_dn, signal_dn

FRAME_BLOCK = 256


def block_generator(noise_seed: int, block: int, realization: int,
                    channel: int = 0) -> np.random.Generator:
    """The generator of frame block ``block``, realization ``realization`` (and, for a
    two-axis head's y channel, ``channel = 1``: a stream of its own)."""
    key = (2, block, realization) + ((channel,) if channel else ())
    return np.random.Generator(np.random.SFC64(np.random.SeedSequence(noise_seed, spawn_key=key)))


def expose_block(irradiance: np.ndarray, conv: Conversion, *, noise_seed: int, block: int,
                 realizations: int, out: tuple[np.ndarray, np.ndarray] | None = None,
                 channel: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Expose the frames of one block.

    Parameters
    ----------
    irradiance : (n <= FRAME_BLOCK, n_pixels) float32
        Frames ``block * FRAME_BLOCK .. + n`` of the sweep (W m^-2 nm^-1).
    conv : Conversion
    noise_seed, block, realizations : int
    out : (dn, flags), optional
        Integer arrays (n, realizations, n_pixels) to fill, e.g. views of file rows.
    channel : int
        0 for the x channel, 1 for a two-axis head's y channel (its own noise stream).

    Returns
    -------
    dn : (n, realizations, n_pixels), uint32 unless ``out`` says otherwise
    flags : (n, realizations, n_pixels), uint8 unless ``out`` says otherwise
    """
    n, n_pix = irradiance.shape
    if n > FRAME_BLOCK:
        raise ValueError(f"a block holds at most {FRAME_BLOCK} frames, got {n}")
    if out is None:
        out = (np.empty((n, realizations, n_pix), np.uint32),
               np.empty((n, realizations, n_pix), np.uint8))
    dn, flags = out
    signal = signal_dn(irradiance, conv)
    sigma = noise_sigma_dn(signal, conv)
    level0 = signal + np.float32(conv.bias_dn + 0.5)
    z = np.empty((FRAME_BLOCK, n_pix), np.float32)
    for r in range(realizations):
        rng = block_generator(noise_seed, block, r, channel)
        if conv.poisson:
            # always a full block of draws, so frame f's stream does not depend on n
            mean_e = np.zeros((FRAME_BLOCK, n_pix))
            mean_e[:n] = signal * conv.gain_e_per_dn
            electrons = rng.poisson(mean_e)[:n]
            rng.standard_normal(out=z, dtype=np.float32)
            level = (electrons / conv.gain_e_per_dn + (conv.bias_dn + 0.5)).astype(np.float32)
            level += sigma * z[:n]
        else:
            rng.standard_normal(out=z, dtype=np.float32)
            level = z[:n]
            level *= sigma
            level += level0
        digitise(level, conv, dn[:, r], flags[:, r])
    return dn, flags


def expose_frames(irradiance: np.ndarray, conv: Conversion, *, noise_seed: int,
                  realizations: int, first_frame: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Expose a whole in-memory sweep, block by block (frames numbered from ``first_frame``,
    a multiple of :data:`FRAME_BLOCK`); same result as the streaming ``expose`` command.

    Returns dn (n, realizations, n_pixels) uint32 and flags (n, realizations, n_pixels) uint8.
    """
    if first_frame % FRAME_BLOCK:
        raise ValueError(f"first_frame {first_frame} is not a multiple of {FRAME_BLOCK}")
    n, n_pix = irradiance.shape
    dn = np.empty((n, realizations, n_pix), np.uint32)
    flags = np.empty((n, realizations, n_pix), np.uint8)
    for lo in range(0, n, FRAME_BLOCK):
        hi = min(lo + FRAME_BLOCK, n)
        expose_block(np.asarray(irradiance[lo:hi], np.float32), conv, noise_seed=noise_seed,
                     block=(first_frame + lo) // FRAME_BLOCK, realizations=realizations,
                     out=(dn[lo:hi], flags[lo:hi]))
    return dn, flags
