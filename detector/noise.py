"""Temporal noise streams: reproducible, independent per frame and realization.

A ``SeedSequence`` per frame costs more to build than exposing the frame (measured in
``benchmarks/expose.py``; figures in docs/benchmarks.md). Frames are therefore grouped
in fixed blocks of :data:`FRAME_BLOCK` consecutive frames, each block with a stream of
its own:

* Gaussian shot noise (the default): block b draws from
  ``Generator(SFC64(SeedSequence(noise_seed, (2, b))))``; realization r takes the r-th
  stretch of FRAME_BLOCK x n_pixels normal deviates, frame f the row f mod FRAME_BLOCK
  of it. Every stretch has the same length whatever the data, so frame f, realization r
  is a pure function of (noise_seed, f, r): the same whatever chunks the frames are
  processed in and however many realizations are asked (K = 3 gives the first three of
  K = 10).
* Exact Poisson shot noise: block b, realization r has its own generator,
  ``SeedSequence(noise_seed, (2, b, r))`` (a Poisson draw consumes a data-dependent
  number of bits, so stretches of one stream could not be placed in advance).

A two-axis head's y channel appends ``1`` to these keys: a stream of its own. Frames
are independent (disjoint stretches of one stream, or different streams).

The Gaussian draws are :func:`standard_normal`: the Box-Muller transform of the
generator's raw bits, faster than ``Generator.standard_normal`` (the ziggurat; the
figures are in docs/benchmarks.md), and exact to 6.77 sigma.
"""

from __future__ import annotations

import numpy as np

from detector.cti import transfer_dn
from detector.model import Conversion, digitise, noise_sigma_dn, signal_dn

FRAME_BLOCK = 256

_TWO_PI_2M24 = np.float32(2.0 * np.pi / 2**24)
_2M32 = np.float32(2.0**-32)


def standard_normal(rng: np.random.Generator, n: int,
                    out: np.ndarray | None = None) -> np.ndarray:
    """``n`` independent standard normal deviates, float32, from ``rng``'s raw bits.

    Parameters
    ----------
    rng : numpy.random.Generator
        Its bit generator supplies ceil(n / 2) 64-bit words.
    n : int
    out : float32 array of n elements, optional
        Where to put them (C-contiguous; any shape).

    Returns
    -------
    (n,) float32

    Notes
    -----
    Box-Muller: with h = ceil(n / 2) words split into 32-bit halves a_j (the first h)
    and b_j (the last h),

        u_j = (a_j + 1/2) 2^-32,   t_j = 2 pi (floor(b_j / 2^8) + 1/2) 2^-24,
        z_j = sqrt(-2 ln u_j) cos t_j,   z_{h+j} = sqrt(-2 ln u_j) sin t_j,

    are independent N(0, 1). ``u`` is formed in float32 (exact where it matters, in the
    tail; rounded to 24 bits near 1), so ``u >= 2^-33`` and |z| <= sqrt(66 ln 2) = 6.77:
    the tail beyond carries a probability of 1.3e-11. The same generator state gives the
    same deviates on the same numpy build; numpy's SIMD ``log``/``sin``/``cos`` may differ
    in the last bit on another CPU family.
    """
    h = (n + 1) // 2
    bits = rng.bit_generator.random_raw(h).view(np.uint32)
    a, b = bits[:h], bits[h:]
    r = a.astype(np.float32)
    r += np.float32(0.5)
    r *= _2M32
    np.log(r, out=r)
    r *= np.float32(-2.0)
    np.sqrt(r, out=r)
    b >>= np.uint32(8)
    t = b.astype(np.float32)
    t += np.float32(0.5)
    t *= _TWO_PI_2M24
    flat = None if out is None else out.reshape(-1)
    inplace = flat is not None and flat.size >= 2 * h
    z = flat[:2 * h] if inplace else np.empty(2 * h, np.float32)
    np.cos(t, out=z[:h])
    np.sin(t, out=z[h:])
    z[:h] *= r
    z[h:] *= r
    if flat is not None and not inplace:  # n odd and exactly n elements given
        flat[:] = z[:n]
        return flat
    return z[:n]


def block_generator(noise_seed: int, block: int, realization: int | None = None,
                    channel: int = 0) -> np.random.Generator:
    """The generator of frame block ``block`` (Gaussian mode) or of its realization
    ``realization`` (Poisson mode); for a two-axis head's y channel, ``channel = 1``."""
    key = (2, block) + (() if realization is None else (realization,))
    key += (channel,) if channel else ()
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
    signal = transfer_dn(signal_dn(irradiance, conv), conv.cti, conv.gain_e_per_dn)
    sigma = noise_sigma_dn(signal, conv)
    level0 = signal + np.float32(conv.bias_dn + 0.5)
    z = np.empty((FRAME_BLOCK, n_pix), np.float32)
    block_rng = None if conv.poisson else block_generator(noise_seed, block, None, channel)
    for r in range(realizations):
        if conv.poisson:
            rng = block_generator(noise_seed, block, r, channel)
            # always a full block of draws, so frame f's stream does not depend on n
            mean_e = np.zeros((FRAME_BLOCK, n_pix))
            mean_e[:n] = signal * conv.gain_e_per_dn
            electrons = rng.poisson(mean_e)[:n]
            standard_normal(rng, z.size, out=z)
            level = (electrons / conv.gain_e_per_dn + (conv.bias_dn + 0.5)).astype(np.float32)
            level += sigma * z[:n]
        else:
            standard_normal(block_rng, z.size, out=z)  # stretch r of the block's stream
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
