"""Fruit detectors: an RGB-D frame → boxes with class `ripe` / `unripe` and a score.

Every detector answers `detect(frame) -> list[Detection]`. A detection carries its box and,
when the detector knows them, the pixels of the fruit's visible surface; the pipeline uses
those pixels to localise the fruit (a box-only detector, such as YOLO, leaves them out and the
pipeline finds the surface inside the box from depth).

- `ColorDetector` (the default, no training): HSV thresholds (the peduncles, green like an
  unripe fruit, are cut out by their own darker, more saturated colour), depth edges that
  split fruit of one colour overlapping in the image (allowing for the depth noise the frame
  itself shows), and connected components.
  Before the thresholds it balances the frame's white (`light_gains`): a tinted light moves
  every hue, and the robot's own grey cup, in view in every frame, tells by how much.
- `MaskDetector`: the simulator's segmentation mask, i.e. ground truth — for calibration and
  tests only, never for a reported result of the camera pipeline.
- `yolo`: another detector behind the same interface (`vgpa_cli.perception.yolo`, optional).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from vgpa_cli.errors import VgpaError
from vgpa_cli.perception.geometry import metric_depth
from vgpa_cli.perception.detection import LABELS, Detection, Detector
from vgpa_cli.sim.camera import NO_RETURN, Frame

_SQUARE = np.ones((3, 3), dtype=bool)
_STEM_CUT = np.ones((1, 5), dtype=bool)
_LINK_SHIFT = 24


def _detections_from_mask(mask: np.ndarray, label: str, min_pixels: int,
                          structure: np.ndarray = _SQUARE) -> list[Detection]:
    """Connected components of `mask` → one detection each (small specks dropped)."""
    lab, n = ndimage.label(mask, structure=structure)
    if n == 0:
        return []
    out = []
    for k, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None:
            continue
        sub = lab[sl] == k
        rr, cc = np.nonzero(sub)
        if len(rr) < min_pixels:
            continue
        rr = rr + sl[0].start
        cc = cc + sl[1].start
        # support: a 30-px component (a fruit 80 % hidden) scores 0.63, a whole one ~1
        score = float(1.0 - np.exp(-len(rr) / 30.0))
        out.append(Detection(int(cc.min()), int(rr.min()), int(cc.max()) + 1, int(rr.max()) + 1,
                             label, score, rr, cc))
    return out


def remove_stems(mask: np.ndarray) -> np.ndarray:
    """Opening with a horizontal 5-px line: the hanging peduncles (3–4 px wide in this
    camera, about vertical) vanish, fruit (≥ 12 px across) stay."""
    return ndimage.binary_opening(mask, structure=_STEM_CUT)


def depth_noise(z: np.ndarray, valid: np.ndarray) -> float:
    """The std (m) of a metric depth image's pixel noise, from the image itself: the median
    absolute second difference along rows and columns over `valid` pixel triples, scaled to a
    Gaussian σ (a second difference of white noise has std σ√6; 1.4826·MAD is a Gaussian's
    σ). A fruit's own curvature adds ~0.1 mm at this camera's 1.4 mm pixels, and the triples
    that straddle an outline are outliers the median ignores. 0 with too few triples."""
    d2 = []
    for a, v in ((z, valid), (z.T, valid.T)):
        ok = v[:-2] & v[1:-1] & v[2:]
        d2.append((a[:-2] - 2.0 * a[1:-1] + a[2:])[ok])
    s = np.concatenate(d2)
    if len(s) < 50:
        return 0.0
    return float(1.4826 * np.median(np.abs(s - np.median(s))) / np.sqrt(6.0))


def depth_edges(depth: np.ndarray, near: float, far: float, jump: float,
                valid: np.ndarray | None = None, k: float = 3.0, window: int = 5
                ) -> np.ndarray:
    """Pixels where the metric depth jumps by more than `jump` (m) to a 4-neighbour: the
    outline of a nearer fruit over a farther one of the same colour.

    With `valid` (the pixels that may be fruit and returned depth) the cut allows for the
    frame's depth noise σ̂ measured over them (`depth_noise`). Noise makes neighbours on one
    smooth surface differ by σ̂√2, so when k·σ̂√2 exceeds `jump` the raw cut shreds every
    fruit (σ = 2 mm: 70 % of targets found, 3 mm: none). Then the depth is median-filtered
    first (`window`², which keeps steps; pixels outside `valid` — background, dropout — are
    filled from the nearest valid one so they do not drag a fruit's outline) and the cut is
    max(jump, k·σ_m√2), σ_m = 1.2533·σ̂/window being the median's std. Below that the depth
    and the cut are the raw ones: a clean frame (σ̂ ≈ 0.13 mm, its fruit's curvature) gets
    exactly the edges it got before."""
    z = metric_depth(depth, near, far)
    sigma = 0.0 if valid is None else depth_noise(z, valid)
    if k * sigma * np.sqrt(2.0) > jump:  # σ̂ > 0 only with `valid` pixels to measure
        idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
        z = ndimage.median_filter(z[idx[0], idx[1]], size=window, mode="nearest")
        jump = max(jump, k * 1.2533 * sigma / window * np.sqrt(2.0))
    e = np.zeros(z.shape, dtype=bool)
    dx = np.abs(np.diff(z, axis=1)) > jump
    dy = np.abs(np.diff(z, axis=0)) > jump
    # mark the far side of each jump: the nearer fruit keeps its whole outline
    farther_x = z[:, 1:] > z[:, :-1]
    e[:, 1:] |= dx & farther_x
    e[:, :-1] |= dx & ~farther_x
    farther_y = z[1:, :] > z[:-1, :]
    e[1:, :] |= dy & farther_y
    e[:-1, :] |= dy & ~farther_y
    return e


def hsv(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue (deg, [0, 360)), saturation and value ([0, 1]) of an RGB uint8 image."""
    f = rgb.astype(np.float32) / 255.0
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    mx = np.maximum(np.maximum(r, g), b)
    mn = np.minimum(np.minimum(r, g), b)
    c = mx - mn
    safe = np.where(c > 0, c, 1.0)
    h = np.where(mx == r, ((g - b) / safe) % 6.0,
                 np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0)) * 60.0
    h = np.where(c > 0, h, 0.0)
    s = np.where(mx > 0, c / np.where(mx > 0, mx, 1.0), 0.0)
    return h, s, mx


CUP_CHROMA = (0.3202, 0.3301, 0.3494)
"""The cup's median r, g, b chromaticity (each channel / their sum) as rendered under the
white light: the same to 4 digits on every unshifted frame measured (its albedo
GripperConfig.rgba = (0.62, 0.64, 0.68) gives 0.3196, 0.3299, 0.3505; uint8 rounding)."""


def light_gains(rgb: np.ndarray, reference=CUP_CHROMA, min_v: int = 70,
                max_chroma: tuple[float, ...] = (0.30, 0.12), min_pixels: int = 100,
                stride: int = 2) -> np.ndarray | None:
    """Per-channel gains that undo the light's tint, from the frame's neutral pixels (white
    patch on a known grey: the cup), or None when too few of them are seen.

    Neutral pixels are those lit (max ≥ `min_v`; the near-black gutter stays below it), not
    the white background (255, 255, 255 whatever the light) and of low chroma (max − min
    ≤ `max_chroma`·max). Their median chromaticity against `reference` gives the gains
    g_c = reference_c / median_c (chromaticities: the brightness is about kept). A second
    pass, on the balanced colours with the tighter chroma bound, drops what the first let
    in (the yellowish-white unripe fruit, S ≈ 0.18). It looks at every `stride`-th row and
    column only, which gives the same gains to 3 digits at a quarter of the cost.

    TinyRenderer's `lightColor` scales its diffuse and specular terms only, not the ambient
    one: measured, a lit pixel moves by about 0.3·(L_c − 1) (L_R = 1.3: ×1.07-1.10) and a
    shadowed one not at all. So the gains are 1 / (1 + k(L_c − 1)), k ≈ 0.3 the cup's lit
    share — the inverse of the image's tint, not of the light's scales — and one gain per
    channel is exact for pixels lit as the cup is on average, approximate for the rest."""
    sub = rgb[::stride, ::stride]  # every 2nd row and column: the cup still gives ~700 px
    r, g, b = (sub[..., c].astype(np.int16) for c in range(3))
    # elementwise over the three planes (a reduction over the last axis is ~30× slower)
    mx = np.maximum(np.maximum(r, g), b)
    mn = np.minimum(np.minimum(r, g), b)
    # candidates, loose enough for any gain in [0.7, 1.3]; the passes below decide
    cand = (mn < 255) & (mx >= int(0.7 * min_v)) & ((mx - mn) * 2 <= mx)
    p = np.stack([r[cand], g[cand], b[cand]], axis=1).astype(np.float32)
    gains = np.ones(3, dtype=np.float32)
    for bound in max_chroma:
        q = p * gains
        qmx, qmn = q.max(axis=1), q.min(axis=1)
        neutral = (qmx >= min_v) & ((qmx - qmn) <= bound * qmx)
        if neutral.sum() < min_pixels:
            return None
        n = p[neutral]
        med = np.median(n / n.sum(axis=1, keepdims=True), axis=0)
        gains = np.asarray(reference, dtype=np.float32) / med
    return gains


def white_balance(rgb: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """`rgb` with each channel scaled by its gain (rounded, clipped to uint8), but for the
    background: the renderer's clear colour, white under any light, stays white."""
    out = np.clip(np.rint(rgb.astype(np.float32) * gains), 0, 255).astype(np.uint8)
    bg = (rgb == 255).all(axis=-1)
    out[bg] = 255
    return out


@dataclass
class ColorDetector:
    """HSV thresholds + connected components; no training.

    The scene's colours: ripe fruit red (hue ≈ 355°, S > 0.6), unripe fruit green (hue 80–130°,
    S 0.4–0.7) or white (a yellowish white: hue 50–80°, S 0.12–0.25), peduncles dark green, the
    cup grey-blue (hue ≈ 220°, S < 0.1), the gutter near black, the background white (S = 0).
    """

    name: str = "color"
    ripe_hue: tuple[float, float] = (330.0, 25.0)
    """Red hue band (deg), wrapping through 0."""
    ripe_min_s: float = 0.45
    unripe_hue: tuple[float, float] = (40.0, 170.0)
    """Green-to-yellowish-white hue band (deg)."""
    unripe_min_s: float = 0.07
    """Low, because a white unripe fruit is only slightly tinted; the grey cup and the white
    background are excluded by hue (cup) and by S = 0 (background)."""
    stem_hue: tuple[float, float] = (97.0, 103.0)
    stem_s: tuple[float, float] = (0.65, 0.70)
    stem_max_v: float = 0.46
    """The peduncle's colour (FruitConfig.stem_rgba: hue 100°, S 0.67, rendered V ≤ 0.44).
    Measured on 60 scenes: this box holds every stem pixel and 2 % of unripe-fruit pixels
    (the dark side of the darkest green ones), so stems are cut by colour, not by shape."""
    min_v: float = 0.12
    min_pixels: int = 10
    """Components smaller than this are noise (a fruit 20 % visible covers ≥ 20 px here)."""
    depth_jump: float = 0.003
    """A depth step above this (m) between neighbours separates two fruit of one colour."""
    noise_k: float = 3.0
    """The cut is at least this many σ of the neighbour difference of the depth noise
    measured in the frame (`depth_edges`)."""
    smooth_window: int = 5
    """Median window (px) over a depth too noisy for the raw cut."""
    white_balance: bool = True
    """Balance the light's tint before the thresholds (`light_gains`)."""
    gain_tolerance: float = 0.01
    """Gains within this of 1 are the white light: the frame is classified raw. 310
    unshifted frames (at rest, pushed and in between) gave gains within 0.0015 of 1; a light
    direction shift alone within 0.004."""

    def balanced(self, frame: Frame) -> np.ndarray:
        """The frame's RGB white-balanced, or the very array itself when the light is white
        (within `gain_tolerance`), the cup is out of view or balancing is off."""
        if not self.white_balance:
            return frame.rgb
        gains = light_gains(frame.rgb)
        if gains is None or np.abs(gains - 1.0).max() <= self.gain_tolerance:
            return frame.rgb
        return white_balance(frame.rgb, gains)

    def masks(self, frame: Frame) -> dict[str, np.ndarray]:
        """Per-class full-frame pixel masks, after stem cuts and depth-edge cuts."""
        (r0, c0), crop = self._cropped_masks(frame)
        out = {}
        for label, m in crop.items():
            full = np.zeros(frame.rgb.shape[:2], dtype=bool)
            full[r0:r0 + m.shape[0], c0:c0 + m.shape[1]] = m
            out[label] = full
        return out

    def _cropped_masks(self, frame: Frame) -> tuple[tuple[int, int], dict[str, np.ndarray]]:
        rgb = self.balanced(frame)
        # cheap gate first: only tinted, lit pixels can be fruit (background, gutter and most
        # of the grey cup drop out here, so the hue work runs on a few thousand pixels)
        r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
        # elementwise over the three planes: ~30× faster than a reduction over the last axis
        mx = np.maximum(np.maximum(r, g), b)
        mn = np.minimum(np.minimum(r, g), b)
        gate = ((mx - mn) >= 8) & (mx >= int(self.min_v * 255))  # uint8: mx ≥ mn, no wrap
        rows, cols = np.nonzero(gate)
        h, s, v = hsv(rgb[rows, cols][None])
        h, s, v = h[0], s[0], v[0]
        lo, hi = self.ripe_hue
        ripe = ((h >= lo) | (h <= hi)) & (s >= self.ripe_min_s)
        ulo, uhi = self.unripe_hue
        unripe = (h >= ulo) & (h <= uhi) & (s >= self.unripe_min_s)
        stem = self._stem(h, s, v)
        if rgb is not frame.rgb:
            # the balance is right for pixels lit like the cup, the raw colour for those in
            # shadow (the ambient light is white, `light_gains`); the stem box is narrow
            # (S 0.65-0.70), so a peduncle pixel is a stem when either colour says so
            stem |= self._stem(*(a[0] for a in hsv(frame.rgb[rows, cols][None])))
        unripe &= ~stem
        fruit = ripe | unripe
        if not fruit.any():
            return (0, 0), {label: np.zeros((0, 0), dtype=bool) for label in LABELS}
        # the rest runs on the window around the fruit-coloured pixels only
        pad = 3
        r0 = max(int(rows[fruit].min()) - pad, 0)
        c0 = max(int(cols[fruit].min()) - pad, 0)
        r1 = min(int(rows[fruit].max()) + pad + 1, rgb.shape[0])
        c1 = min(int(cols[fruit].max()) + pad + 1, rgb.shape[1])
        crop = frame.depth[r0:r1, c0:c1]
        valid = np.zeros(crop.shape, dtype=bool)
        valid[rows[fruit] - r0, cols[fruit] - c0] = True
        valid &= crop < NO_RETURN
        edges = depth_edges(crop, frame.near, frame.far, self.depth_jump, valid, self.noise_k,
                            self.smooth_window)
        out = {}
        for label, sel in (("ripe", ripe), ("unripe", unripe)):
            m = np.zeros((r1 - r0, c1 - c0), dtype=bool)
            m[rows[sel] - r0, cols[sel] - c0] = True
            # the 3×3 opening drops anti-aliased stem edges and specks
            out[label] = ndimage.binary_opening(m & ~edges, structure=_SQUARE)
        return (r0, c0), out

    def _stem(self, h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
        slo, shi = self.stem_hue
        return ((h >= slo) & (h <= shi) & (s >= self.stem_s[0]) & (s <= self.stem_s[1])
                & (v <= self.stem_max_v))

    def detect(self, frame: Frame) -> list[Detection]:
        (r0, c0), crop = self._cropped_masks(frame)
        out: list[Detection] = []
        for label, m in crop.items():
            for d in _detections_from_mask(m, label, self.min_pixels):
                d.rows, d.cols = d.rows + r0, d.cols + c0
                d.x0, d.x1, d.y0, d.y1 = d.x0 + c0, d.x1 + c0, d.y0 + r0, d.y1 + r0
                out.append(d)
        return out


class MaskDetector:
    """Ground truth from the simulator's segmentation mask (calibration and tests only).

    `labels` maps body uid → `ripe` / `unripe`; `source`, if given, is called on every frame
    for the current map (a world's uids change when it loads another scenario). Each fruit
    body is one detection (pixels of its fruit link, peduncle removed), score 1."""

    name = "mask"

    def __init__(self, labels: dict[int, str] | None = None,
                 source: Callable[[], dict[int, str]] | None = None,
                 min_pixels: int = 4) -> None:
        if labels is None and source is None:
            raise VgpaError("the mask detector needs the fruit labels (body uid → class)")
        self.labels = dict(labels or {})
        self.source = source
        self.min_pixels = min_pixels

    def detect(self, frame: Frame) -> list[Detection]:
        labels = self.source() if self.source is not None else self.labels
        seg = frame.segmentation
        uid = seg & ((1 << _LINK_SHIFT) - 1)
        link = (seg >> _LINK_SHIFT) - 1
        out: list[Detection] = []
        for u, label in labels.items():
            m = remove_stems((uid == u) & (link >= 0) & (seg >= 0))
            rr, cc = np.nonzero(m)
            if len(rr) < self.min_pixels:
                continue
            out.append(Detection(int(cc.min()), int(rr.min()), int(cc.max()) + 1,
                                 int(rr.max()) + 1, label, 1.0, rr, cc))
        return out


DETECTORS = ("color", "mask", "yolo")


def make_detector(name: str, world=None, weights: str | None = None) -> Detector:
    """A detector by name: `color` (default), `mask` (needs `world`), `yolo` (needs the
    optional yolo extra and `weights`)."""
    if name == "color":
        return ColorDetector()
    if name == "mask":
        if world is None:
            raise VgpaError("the mask detector reads the simulator: it needs a world")
        return MaskDetector(source=world.fruit_uid_labels)
    if name == "yolo":
        try:
            from vgpa_cli.perception.yolo import YoloDetector  # optional, heavy
        except ImportError as e:
            raise VgpaError(f"the yolo detector is not available ({e}); install the yolo extra: "
                            "pip install -e '.[yolo]'") from None
        return YoloDetector(weights=weights)
    raise VgpaError(f"unknown detector '{name}' (choose from {', '.join(DETECTORS)})")
