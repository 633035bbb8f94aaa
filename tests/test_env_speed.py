"""The replacements issue 31's speed-up rests on compute exactly what they replaced.

The golden trials (`test_env_golden.py`) show the env unchanged on recorded trials; these
check the pieces on inputs no trial reaches — signed zeros, infinities, NaNs, ties — so the
equality is not luck of the recorded scenes.
"""

from __future__ import annotations

import numpy as np

from vgpa_cli.envs.vectors import axis_order as _axis_order
from vgpa_cli.perception.noise import VIS_EDGES, NoiseModel
from vgpa_cli.perception.visibility import cross

SPECIAL = np.array([0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan, 1e-300, -1e300, 5e-324])


def _same(x: np.ndarray, y: np.ndarray) -> bool:
    return (x.shape == y.shape and x.dtype == y.dtype
            and np.array_equal(x, y, equal_nan=True)
            and np.array_equal(np.signbit(x), np.signbit(y)))


def test_cross_is_numpys_cross_bit_for_bit():
    rng = np.random.default_rng(0)
    with np.errstate(all="ignore"):
        for k in range(3000):
            n = int(rng.integers(1, 7))
            if k % 3 == 0:
                a, b = rng.choice(SPECIAL, (n, 3)), rng.choice(SPECIAL, (n, 3))
            else:
                a, b = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
            assert _same(cross(a, b), np.cross(a, b))
            assert _same(cross(a, [0.0, 0.0, 1.0]), np.cross(a, [0.0, 0.0, 1.0]))


def test_visibility_bin_is_the_searchsorted_one():
    def searchsorted_bin(v):  # the bin as it was computed before
        return int(np.clip(np.searchsorted(VIS_EDGES, v, side="right") - 1, 0,
                           len(VIS_EDGES) - 2))

    values = [*np.linspace(-0.5, 1.5, 2001), *VIS_EDGES, *SPECIAL,
              *(np.nextafter(e, s) for e in VIS_EDGES for s in (-2.0, 2.0)),
              *(k / 61 for k in range(62))]
    for v in values:
        assert NoiseModel.vis_bin(v) == searchsorted_bin(v), v
        assert NoiseModel.vis_bin(float(v)) == searchsorted_bin(float(v)), v


def test_obstacle_order_is_the_per_obstacle_hypot_sort():
    """One np.hypot over all obstacles orders them as a call per obstacle did, ties kept in
    their order."""
    rng = np.random.default_rng(1)
    for k in range(3000):
        n = int(rng.integers(0, 6))
        rel = rng.normal(0.0, 0.03, (n, 3))
        if k % 4 == 0 and n > 1:
            rel[1] = rel[0] * np.array([-1.0, 1.0, 1.0])  # a tie across the axis
        rel = rel.tolist()
        want = sorted(range(n), key=lambda i: float(np.hypot(rel[i][0], rel[i][1])))
        assert _axis_order(rel) == want
