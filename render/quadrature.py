"""Quadrature rules of the deterministic integrator: the aperture, the disc's steps, its chords.

Pure numpy, float64. The disc is parametrised by its measuring-axis angle psi and its
chord coordinate v (both in the Sun's tangent plane, in units of the disc's radius):

    p_x = sin psi,    p_y = v cos psi,    psi in [-pi/2, pi/2],  v in [-1, 1],

so that dp_x dp_y = cos^2 psi dpsi dv and the limb is the boundary of the rectangle (no
ray is ever drawn outside the disc, and no discontinuity lies inside the domain).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Fine Gauss-Legendre points per panel of the discretised chord measure.
FINE_POINTS = 48


def gauss_legendre(n: int, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the n-point Gauss-Legendre rule on [lo, hi]."""
    x, w = np.polynomial.legendre.leggauss(n)
    return lo + (x + 1.0) * (0.5 * (hi - lo)), w * (0.5 * (hi - lo))


def disc_steps(n: int) -> np.ndarray:
    """The n + 1 step boundaries psi_j = -pi/2 + j pi / n across the disc (rad)."""
    return np.linspace(-0.5 * np.pi, 0.5 * np.pi, n + 1)


def gauss_rules(values: np.ndarray, weights: np.ndarray, n: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """n-point Gauss rules of discrete measures, one per row.

    Parameters
    ----------
    values, weights : (J, M) arrays
        Row j is the measure sum_m weights[j, m] delta(v - values[j, m]) (weights >= 0).
    n : int
        Nodes per rule (n <= M).

    Returns
    -------
    nodes, node_weights : (J, n) arrays
        Rows of zero mass get the Gauss-Legendre nodes of [-1, 1] and zero weights.

    Notes
    -----
    The Stieltjes procedure gives the recurrence coefficients (alpha_k, beta_k) of the
    measure's monic orthogonal polynomials; the nodes are the eigenvalues of the Jacobi
    matrix and the weights the mass times the squared first components of its
    eigenvectors (Golub & Welsch 1969). The rule integrates every polynomial of degree
    < 2n exactly against the measure.
    """
    mass = weights.sum(axis=1)
    live = mass > 0
    w = np.where(live[:, None], weights / np.where(live, mass, 1.0)[:, None],
                 1.0 / weights.shape[1])
    alpha, beta = np.zeros((len(w), n)), np.zeros((len(w), n))
    prev, cur, norm_prev = np.zeros_like(values), np.ones_like(values), np.ones(len(w))
    for k in range(n):
        norm = np.sum(w * cur * cur, axis=1)
        alpha[:, k] = np.sum(w * values * cur * cur, axis=1) / norm
        if k:
            beta[:, k] = norm / norm_prev
        cur, prev, norm_prev = (values - alpha[:, k:k + 1]) * cur - beta[:, k:k + 1] * prev, \
            cur, norm
    jacobi = np.zeros((len(w), n, n))
    idx = np.arange(n)
    jacobi[:, idx, idx] = alpha
    off = np.sqrt(beta[:, 1:])
    jacobi[:, idx[:-1], idx[1:]] = off
    jacobi[:, idx[1:], idx[:-1]] = off
    nodes, vectors = np.linalg.eigh(jacobi)
    node_weights = vectors[:, 0, :] ** 2 * mass[:, None]
    fallback = np.polynomial.legendre.leggauss(n)[0]
    return np.where(live[:, None], nodes, fallback), np.where(live[:, None], node_weights, 0.0)


def chord_measure(weight: Callable[[np.ndarray, np.ndarray], np.ndarray], psi: np.ndarray,
                  gap: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The known factor along the chord at each psi, as a discrete measure in v.

    Parameters
    ----------
    weight : callable(p_x, p_y) -> array
        The integrand's known factor at disc points (radiance times dOmega / dp_x dp_y),
        zero where the disc is dark (a sunspot).
    psi : (J,) array
        Where (rad).
    gap : (J,) array, or a tuple (lo, hi) of (J,) arrays, optional
        Half-width in v of a dark stretch centred on v = 0 (a sunspot on the measuring
        axis), or the dark stretch [lo, hi] itself (the part of the chord behind an
        occulting limb); the measure is discretised on each side of it.

    Returns
    -------
    v, w : (J, 2 FINE_POINTS) arrays
        Points and masses: sum_m w[j, m] f(v[j, m]) = int W(psi_j, v) f(v) dv to rounding
        for smooth f, with W = weight(sin psi, v cos psi) cos^2 psi (per unit psi).

    Notes
    -----
    The radiance falls to its limb value like mu = cos psi sqrt(1 - v^2) / sqrt(1 + r^2)
    (powers of a square root in v); with v = sin phi each panel's integrand is smooth in
    phi, so ``FINE_POINTS`` Gauss-Legendre points per panel give its moments to rounding.
    """
    if isinstance(gap, tuple):                              # (lo, hi): any dark stretch
        lo, hi = (np.clip(g, -1.0, 1.0)[:, None] for g in gap)
        hi = np.maximum(hi, lo)
    else:
        g = (np.zeros_like(psi) if gap is None else np.clip(gap, 0.0, 1.0))[:, None]
        lo, hi = -g, g
    t, tw = gauss_legendre(FINE_POINTS, 0.0, 1.0)
    edge_lo, edge_hi = -np.arcsin(lo), np.arcsin(hi)
    half_lo, half_hi = 0.5 * np.pi - edge_lo, 0.5 * np.pi - edge_hi   # panels' lengths in phi
    phi = np.concatenate([-(edge_lo + t * half_lo), edge_hi + t * half_hi], axis=1)
    dphi = np.concatenate([tw * half_lo, tw * half_hi], axis=1)
    v = np.sin(phi)
    c = np.cos(psi)[:, None]
    w = weight(np.broadcast_to(np.sin(psi)[:, None], v.shape), v * c) * c * c \
        * np.cos(phi) * dphi
    return v, np.where((v <= lo) | (v >= hi), w, 0.0)


def chord_rules(weight, psi: np.ndarray, n: int, gap: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Gauss rules along the chords of the disc, one per psi (arguments: :func:`chord_measure`).

    Returns
    -------
    v, w : (J, n) arrays
        Chord nodes and weights: sum_k w[j, k] f(v[j, k]) ~ int W(psi_j, v) f(v) dv.

    Notes
    -----
    The rule carries the radiance and the solid angle exactly; what is left for it, the
    rest of the integrand (the ray's cosine and Fresnel transmittance, and where it
    lands), is smooth and nearly constant along a chord: n = 2 is exact for its cubic
    part in v (p_y enters the landing position linearly with a cross angle, and
    quadratically without).
    """
    return gauss_rules(*chord_measure(weight, psi, gap), n)


def step_scales(weight, psi: np.ndarray, gap_of_psi=None, breaks=(), points: int = 8
                ) -> np.ndarray:
    """Each step's exact share of the known factor over its trapezoid-rule share, (J - 1,).

    With Q(psi) = int W(psi, v) dv, step j's mass int_{psi_j}^{psi_j+1} Q dpsi (by
    ``points``-point Gauss-Legendre on each piece of the step between ``breaks``, the
    psi where Q has a kink: a sunspot's ends) over dpsi (Q_j + Q_j+1) / 2; 1 where both
    vanish. ``gap_of_psi(psi)`` gives :func:`chord_measure`'s gap at any psi.
    """
    def mass(at):
        return chord_measure(weight, at, None if gap_of_psi is None else gap_of_psi(at))[1] \
            .sum(axis=1)

    t, tw = gauss_legendre(points, 0.0, 1.0)
    cuts = np.column_stack([psi[:-1], *(np.clip(b, psi[:-1], psi[1:]) for b in sorted(breaks)),
                            psi[1:]])
    lo, d = cuts[:, :-1, None], np.diff(cuts, axis=1)[:, :, None]
    inner = (mass((lo + t * d).ravel()).reshape((*d.shape[:2], points)) * tw * d).sum((1, 2))
    q = mass(psi)
    trapezoid = 0.5 * np.diff(psi) * (q[:-1] + q[1:])
    return np.where(trapezoid > 0, inner / np.where(trapezoid > 0, trapezoid, 1.0), 1.0)


@dataclass(frozen=True)
class DiscGrid:
    """The structured grid of every frame, in the disc's and the aperture's coordinates.

    Attributes
    ----------
    a, a_weight : (N_a,) Gauss-Legendre nodes and weights on [-1, 1], mapped onto each
        direction's clear stretch of the aperture
    psi : (N_psi + 1,) step boundaries across the disc (rad)
    v, v_weight : (N_psi + 1, N_v) chord nodes and weights (weights per unit psi)
    step_scale : (N_psi,) each step's exact mass over its trapezoid's (:func:`step_scales`)
    """

    a: np.ndarray
    a_weight: np.ndarray
    psi: np.ndarray
    v: np.ndarray
    v_weight: np.ndarray
    step_scale: np.ndarray

    @property
    def rays_per_frame(self) -> int:
        """Aperture nodes x chord nodes x step boundaries."""
        return self.a.size * self.v.size

    @property
    def lines(self) -> int:
        """Polylines across the disc: one per aperture node and chord node."""
        return self.a.size * self.v.shape[1]


def disc_grid(weight, aperture_nodes: int, chord_nodes: int, steps: int,
              gap: Callable[[np.ndarray], np.ndarray] | None = None,
              gap_ends: tuple[float, ...] = (), hidden=None) -> DiscGrid:
    """The grid for a disc of known ``weight`` (see :func:`chord_measure`).

    ``gap(p_x)``, if given, is the dark half-width in p_y at p_x (a sunspot), and
    ``gap_ends`` the p_x where it opens and closes. ``hidden``, if given instead, is
    ``(of_psi, kinks)``: ``of_psi(psi)`` the dark stretch (lo, hi) in v of each chord
    (an occulting limb) and ``kinks`` the p_x where the chords' dark share has a kink.
    """
    a, aw = gauss_legendre(aperture_nodes, -1.0, 1.0)
    psi = disc_steps(steps)

    def gap_of_psi(at):
        c = np.cos(at)
        return np.where(c > 0, gap(np.sin(at)) / np.where(c > 0, c, 1.0), 0.0)

    gaps = None if gap is None else gap_of_psi
    if hidden is not None:
        gaps, gap_ends = hidden
    v, vw = chord_rules(weight, psi, chord_nodes, None if gaps is None else gaps(psi))
    return DiscGrid(a=a, a_weight=aw, psi=psi, v=v, v_weight=vw,
                    step_scale=step_scales(weight, psi, gaps,
                                           [np.arcsin(np.clip(e, -1, 1)) for e in gap_ends]))


def limb_chords(centre: tuple[float, float], radius: float):
    """:func:`disc_grid`'s ``hidden`` for an occulting circle (disc radii).

    Notes
    -----
    The chord at psi, p = (sin psi, v cos psi), is inside the circle |p - C| < rho where
    v cos psi lies within C_y -+ h, h = sqrt(rho^2 - (sin psi - C_x)^2). Its dark share
    has kinks where the circle crosses the limb, p = a u +- sqrt(1 - a^2) u_perp (u =
    C / |C|, a = (1 + |C|^2 - rho^2) / (2 |C|)), and where a chord touches the circle,
    p_x = C_x -+ rho.
    """
    cx, cy = centre

    def of_psi(at):
        c = np.cos(at)
        h2 = radius * radius - (np.sin(at) - cx) ** 2
        h = np.sqrt(np.clip(h2, 0.0, None))
        live = (c > 0) & (h2 > 0)
        safe = np.where(c > 0, c, 1.0)
        return (np.where(live, (cy - h) / safe, 0.0), np.where(live, (cy + h) / safe, 0.0))

    kinks = [x for x in (cx - radius, cx + radius) if -1 < x < 1]
    dist = math.hypot(cx, cy)
    if dist > 0:
        a = (1 + (dist - radius) * (dist + radius)) / (2 * dist)
        if abs(a) < 1:
            ux, uy = cx / dist, cy / dist
            kinks += [a * ux - s * math.sqrt(1 - a * a) * uy for s in (-1, 1)]
    return of_psi, tuple(kinks)
