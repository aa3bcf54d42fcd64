"""Shared test material: the closed-form, pixel-integrated image of the limb-darkened Sun."""

import numpy as np
import pytest

from validation.profile import projected_disc

N_PIXELS = 150
RADIUS_PX = 16.6
#: Neckel & Labs at 700.875 nm.
LIMB = (0.37885, 1.25553, -1.70908, 2.19647, -1.59554, 0.47378)
_SUB = (np.arange(64) + 0.5) / 64 - 0.5


def band_profile(centre, scale=1.0, background=0.0, radius=RADIUS_PX):
    """Pixel-integrated limb-darkened band centred at ``centre`` (pixel index, or an
    array of them: one strip each)."""
    i = np.arange(N_PIXELS)[:, None] + _SUB[None, :]
    c = np.asarray(centre, np.float64)[..., None, None]
    return scale * projected_disc(i - c, radius, LIMB).mean(-1) + background


@pytest.fixture(scope="session")
def profile():
    """:func:`band_profile`, for tests."""
    return band_profile
