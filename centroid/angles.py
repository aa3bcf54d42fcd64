"""Positions on the CCD to Sun angles, for one channel and for two orthogonal channels.

Angles are radians. A channel's position is a pixel index (pixel i's centre at i, the
array's centre at (n - 1) / 2); positive angles put the image at higher indices.
"""

from __future__ import annotations

import numpy as np


def position_to_angle(position_px, *, pitch_um: float, focal_length_mm: float,
                      n_pixels: int) -> np.ndarray:
    """The lens model without calibration: angle = atan((x - (n - 1)/2) b / f), rad."""
    offset_mm = (np.asarray(position_px, dtype=np.float64) - (n_pixels - 1) / 2) \
        * pitch_um * 1e-3
    return np.arctan(offset_mm / focal_length_mm)


def angle_to_position(angle_rad, *, pitch_um: float, focal_length_mm: float,
                      n_pixels: int) -> np.ndarray:
    """Inverse of :func:`position_to_angle`: x = (n - 1)/2 + f tan(angle) / b, pixels."""
    return (n_pixels - 1) / 2 + focal_length_mm * np.tan(np.asarray(angle_rad, np.float64)) \
        / (pitch_um * 1e-3)


def two_axis_direction(angle_x_rad, angle_y_rad) -> np.ndarray:
    """The Sun's unit vector in the head frame from the two channels' projected angles.

    Notes
    -----
    Each cylindrical channel measures the Sun's direction projected on its plane: the
    x channel tan(alpha) = s_x / s_z, the y channel tan(beta) = s_y / s_z. Hence
    s = (tan alpha, tan beta, 1) / sqrt(1 + tan^2 alpha + tan^2 beta), shape (..., 3).
    """
    tx, ty = np.tan(np.asarray(angle_x_rad, np.float64)), np.tan(np.asarray(angle_y_rad,
                                                                            np.float64))
    s = np.stack([tx, ty, np.ones_like(tx)], axis=-1)
    return s / np.linalg.norm(s, axis=-1, keepdims=True)


def two_axis_angles(angle_x_rad, angle_y_rad) -> tuple[np.ndarray, np.ndarray]:
    """Off-axis angle theta (from the optical axis) and azimuth phi (from +x), rad."""
    s = two_axis_direction(angle_x_rad, angle_y_rad)
    theta = np.arctan2(np.hypot(s[..., 0], s[..., 1]), s[..., 2])
    return theta, np.arctan2(s[..., 1], s[..., 0])
