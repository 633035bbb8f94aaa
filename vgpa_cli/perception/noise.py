"""A noise model of perceived fruit positions, fitted from the camera pipeline's measured error.

Training runs on simulator state; to make that state look like what the camera would report,
each fruit's position is offset by an error drawn from the distribution measured for fruit
like it — binned by the scenario's occlusion level and by how much of the fruit is visible
(`visibility.ray_visibility`) — and a fruit is missed with the measured miss rate of its bin.
Per bin: detection rate, per-axis bias and spread (m) of estimate − truth. A bin with too few
measurements borrows from the same visibility bin over all levels, then from all data.

The fitted model is data (`vgpa_cli/data/noise_model.json`, written by
`benchmarks/perception.py`), so it can be refitted for another detector without code changes.
"""

from __future__ import annotations

import bisect
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vgpa_cli.errors import VgpaError

VIS_EDGES = (0.0, 0.2, 0.5, 0.8, 1.0001)
"""Visibility bin edges: < 20 % (mostly missed), 20–50 %, 50–80 %, ≥ 80 % visible."""
LEVELS = ("slight", "moderate", "dense")
MIN_SAMPLES = 10
DEFAULT_PATH = "noise_model.json"


@dataclass
class NoiseBin:
    n: int
    """Fruit measured in this bin."""
    detect_rate: float
    """Share of them the pipeline found."""
    bias: tuple[float, float, float]
    """Mean of estimate − truth per axis (m), over the detected ones."""
    std: tuple[float, float, float]
    """Standard deviation of estimate − truth per axis (m)."""
    n_detected: int = 0


@dataclass
class NoiseModel:
    bins: dict[str, NoiseBin]
    """Keyed `level/vis_index`, plus `all/vis_index` and `all/all` fall-backs."""
    detector: str = "color"
    source: dict[str, Any] = field(default_factory=dict)
    """What it was fitted on: suites, frame count, date, code version."""

    @staticmethod
    def vis_bin(visibility: float) -> int:
        # bisect_right is np.searchsorted(side="right") on the sorted edges (a NaN lands past
        # the last edge in both), without the array NumPy made of the edges at every call:
        # `NoisyState` asks this for every fruit at every training step
        return min(max(bisect.bisect_right(VIS_EDGES, visibility) - 1, 0), len(VIS_EDGES) - 2)

    def lookup(self, level: str, visibility: float) -> tuple[float, NoiseBin]:
        """(detection rate, bin for the error) of a fruit. The rate needs only measured fruit,
        the error needs detected ones: a bin of barely visible fruit (mostly missed) gives
        its own rate but borrows its error spread from a wider bin."""
        k = self.vis_bin(visibility)
        keys = (f"{level}/{k}", f"all/{k}", "all/all")
        found = [self.bins[key] for key in keys if key in self.bins]
        rate = next((b.detect_rate for b in found if b.n >= MIN_SAMPLES), found[-1].detect_rate)
        err = next((b for b in found if b.n_detected >= MIN_SAMPLES), found[-1])
        return rate, err

    def sample(self, rng: np.random.Generator, level: str, visibility: float
               ) -> tuple[bool, np.ndarray]:
        """(detected?, offset to add to the true position) for one fruit; always draws one
        uniform and three normals, so the stream of draws does not depend on the outcome."""
        rate, b = self.lookup(level, visibility)
        detected = bool(rng.random() < rate)
        offset = np.asarray(b.bias) + np.asarray(b.std) * rng.standard_normal(3)
        return detected, offset

    # ------------------------------------------------------------------ fitting, files
    @classmethod
    def fit(cls, records: list[dict[str, Any]], detector: str = "color",
            source: dict[str, Any] | None = None) -> NoiseModel:
        """`records`: one per (frame, true fruit): `level`, `visibility`, `detected` and, when
        detected, `error` = estimate − truth (3,)."""
        if not records:
            raise VgpaError("the noise model needs at least one measured fruit")
        groups: dict[str, list[dict[str, Any]]] = {"all/all": list(records)}
        for r in records:
            k = cls.vis_bin(float(r["visibility"]))
            groups.setdefault(f"{r['level']}/{k}", []).append(r)
            groups.setdefault(f"all/{k}", []).append(r)
        bins = {}
        for key, rs in sorted(groups.items()):
            errs = np.array([r["error"] for r in rs if r["detected"]], dtype=float).reshape(-1, 3)
            det = len(errs)
            bias = errs.mean(axis=0) if det else np.zeros(3)
            std = errs.std(axis=0, ddof=1) if det > 1 else np.zeros(3)
            bins[key] = NoiseBin(n=len(rs), detect_rate=det / len(rs),
                                 bias=tuple(float(v) for v in bias),
                                 std=tuple(float(v) for v in std), n_detected=det)
        return cls(bins=bins, detector=detector, source=dict(source or {}))

    def to_json(self) -> dict[str, Any]:
        return {
            "detector": self.detector,
            "vis_edges": list(VIS_EDGES),
            "units": "m",
            "source": self.source,
            "bins": {k: {"n": b.n, "n_detected": b.n_detected, "detect_rate": round(b.detect_rate, 6),
                         "bias": [round(v, 7) for v in b.bias],
                         "std": [round(v, 7) for v in b.std]} for k, b in self.bins.items()},
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> NoiseModel:
        try:
            bins = {k: NoiseBin(n=int(v["n"]), detect_rate=float(v["detect_rate"]),
                                bias=tuple(float(x) for x in v["bias"]),  # type: ignore[arg-type]
                                std=tuple(float(x) for x in v["std"]),  # type: ignore[arg-type]
                                n_detected=int(v.get("n_detected", v["n"])))
                    for k, v in d["bins"].items()}
        except (KeyError, TypeError, ValueError) as e:
            raise VgpaError(f"noise model: malformed bins ({e})") from None
        if "all/all" not in bins:
            raise VgpaError("noise model: the 'all/all' bin is missing")
        return cls(bins=bins, detector=str(d.get("detector", "?")), source=d.get("source", {}))

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        return p

    @classmethod
    def load(cls, path: str | Path | None = None) -> NoiseModel:
        """The model at `path`, or the one shipped with the package."""
        if path is None:
            ref = resources.files("vgpa_cli") / "data" / DEFAULT_PATH
            if not ref.is_file():
                raise VgpaError("no noise model shipped: run benchmarks/perception.py to fit one")
            return cls.from_json(json.loads(ref.read_text()))
        p = Path(path)
        if not p.is_file():
            raise VgpaError(f"noise model file not found: {p}")
        try:
            return cls.from_json(json.loads(p.read_text()))
        except json.JSONDecodeError as e:
            raise VgpaError(f"{p}: not JSON ({e})") from None
