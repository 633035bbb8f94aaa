"""Camera geometry: metric depth and pixel ↔ world through PyBullet's own matrices."""

from __future__ import annotations

import numpy as np


def metric_depth(depth_buffer, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer d ∈ [0, 1] → distance along the optical axis (m):
    z = far·near / (far − (far − near)·d)."""
    d = np.asarray(depth_buffer, dtype=np.float64)
    return far * near / (far - (far - near) * d)
