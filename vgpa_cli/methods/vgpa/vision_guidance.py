"""Vision guidance (paper Sec. III-B, Eq. 3): how many episodes of an epoch take their options
from the perception pipeline instead of the high-level policy.

Early in training most episodes are vision-guided (reliable option supervision while the
high level is still random); the share decays along a logistic curriculum over the epochs and
faster as the smoothed high-level success rises. The option itself comes from the env's
`vision_guided_option()` (push while the perceived ROI holds an obstacle, grasp otherwise).
"""

from __future__ import annotations

import math

import numpy as np



def sigmoid(x: float) -> float:
    """The logistic function 1 / (1 + e^(−x)), safe for large |x|."""
    if x >= 0:
        return 1.0 / (1.0 + math.exp(-x))
    e = math.exp(x)
    return e / (1.0 + e)


def vision_guided_episodes(epoch: int, ema_sr_h: float, m2: int, *, alpha_max: float,
                           alpha_min: float, k: float, tau0: float, lam: float) -> int:
    """Eq. 3: D = ⌊(α_max − (α_max − α_min)·σ(k·(τ − τ0)))·e^(−λ·EMA(sr_h))·M2⌋.

    `epoch` is τ (1-based), `ema_sr_h` the exponentially smoothed high-level success rate,
    `m2` the episodes per epoch. The result is clipped to [0, M2].
    """
    ratio = alpha_max - (alpha_max - alpha_min) * sigmoid(k * (epoch - tau0))
    value = ratio * math.exp(-lam * ema_sr_h) * m2
    # a hair of tolerance so 0.5·4 = 1.9999999 still floors to 2
    return int(min(max(math.floor(value + 1e-9), 0), m2))


def pick_guided_episodes(d: int, m2: int, rng: np.random.Generator) -> set[int]:
    """Which D of the epoch's M2 episodes are vision-guided: spread at random over the epoch,
    so guided and policy episodes interleave and both kinds feed every update."""
    if d <= 0:
        return set()
    return {int(i) for i in rng.choice(m2, size=min(d, m2), replace=False)}
