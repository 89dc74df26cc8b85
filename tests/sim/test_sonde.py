"""Sonde reads: nearest cell, bilinear, clipping, frame in force."""

from __future__ import annotations

import numpy as np
import pytest

from sourcetrack.config import SondeSettings as SondeConfig
from sourcetrack.sim.plume import PlumeField
from sourcetrack.sim.sonde import SondeReader as Sonde


def _linear_plume() -> PlumeField:
    x = np.arange(-9.0, 10.0, 2.0)  # cell centres, 2 m cells
    y = np.arange(-5.0, 6.0, 2.0)
    t = np.array([0.0, 1.0, 2.0])
    base = 3.0 + 0.5 * x[None, :] - 0.25 * y[:, None]
    conc = np.stack([base * k for k in (0.0, 1.0, 2.0)]).astype(np.float32)
    return PlumeField(conc, t, x, y)


def test_bilinear_is_exact_on_a_linear_field():
    plume = _linear_plume()
    for px, py in [(0.3, -1.7), (-6.2, 2.9), (4.0, 0.0)]:
        assert plume.sample(1.5, px, py, "bilinear") == pytest.approx(3.0 + 0.5 * px - 0.25 * py)


def test_nearest_reads_the_containing_cell():
    plume = _linear_plume()
    # (0.3, -1.7) lies in the cell centred on (1, -1).
    assert plume.sample(1.0, 0.3, -1.7, "nearest") == pytest.approx(3.0 + 0.5 - 0.25 * -1.0)


def test_frame_in_force_is_the_last_whole_interval():
    plume = _linear_plume()
    assert plume.frame_index(0.99) == 0
    assert plume.frame_index(1.0) == 1
    assert plume.frame_index(1.99) == 1
    assert plume.frame_index(100.0) == 2  # past the end: the last frame holds


def test_negative_values_are_clipped_and_threshold_applies():
    plume = _linear_plume()
    plume.concentration[:] = -0.004
    sonde = Sonde(SondeConfig(threshold=0.1), plume, np.random.default_rng(0))
    assert sonde.read(1.0, 0.0, 0.0) == 0.0
    assert sonde.read(1.0, 0.0, 0.0) >= 0.0


def test_noise_is_seeded():
    plume = _linear_plume()
    cfg = SondeConfig(noise_std=0.05)
    a = [Sonde(cfg, plume, np.random.default_rng(7)).read(1.0, 0.0, 0.0) for _ in range(2)]
    assert a[0] == a[1]
