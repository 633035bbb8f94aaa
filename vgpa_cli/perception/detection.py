"""What a detector gives: one `Detection` per fruit it sees in a frame, and the `Detector`
interface every detector (colour, mask, YOLO) implements."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vgpa_cli.sim.camera import Frame

LABELS = ("ripe", "unripe")


@dataclass
class Detection:
    """One detected fruit in image coordinates."""

    x0: int
    y0: int
    x1: int
    y1: int
    """Box, pixels, inclusive-exclusive: columns x0..x1−1, rows y0..y1−1."""
    label: str
    """`ripe` or `unripe`."""
    score: float
    """Confidence in [0, 1]."""
    rows: np.ndarray | None = field(default=None, repr=False)
    cols: np.ndarray | None = field(default=None, repr=False)
    """Pixels of the visible fruit surface, or None for a box-only detector."""

    @property
    def n_pixels(self) -> int:
        return 0 if self.rows is None else int(len(self.rows))

    @property
    def centre_px(self) -> tuple[float, float]:
        """(row, column) of the box centre."""
        return (self.y0 + self.y1 - 1) / 2.0, (self.x0 + self.x1 - 1) / 2.0

    def mask(self, height: int, width: int) -> np.ndarray:
        m = np.zeros((height, width), dtype=bool)
        if self.rows is not None:
            m[self.rows, self.cols] = True
        else:
            m[self.y0:self.y1, self.x0:self.x1] = True
        return m


class Detector(Protocol):
    name: str

    def detect(self, frame: Frame) -> list[Detection]:
        """Fruit in `frame`, in no promised order."""
