"""YOLO11 behind the perception interface: offline training on rendered scenes, detection.

`ultralytics` is an optional extra (`pip install -e '.[yolo]'`, made by `make yolo-setup` in
its own `.venv-yolo`, since it needs torchvision and so torch 2.14.1). It is imported only
here and only when used, so the base install never needs it.

Fully offline, by construction rather than by luck:
- `YOLO_OFFLINE=1` before the import (ultralytics then reports itself offline: no telemetry,
  no hub, no update check) and `YOLO_CONFIG_DIR` inside `runs/detectors/`, so its settings
  file lands in the project, not in the user's home;
- the network is built from `yolo11n.yaml` (the architecture ships with the package), never
  from `yolo11n.pt` (that name would be downloaded), and `pretrained=False`;
- `amp=False`: the AMP check would fetch `yolo11n.pt` to compare against (it is skipped on a
  CPU anyway);
- `plots=False`, and the dataset check's font fetch is switched off: ultralytics' dataset
  check asks for `Arial.ttf` (an HTTP HEAD even when offline) only to label plots we do not
  draw.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vgpa_cli.errors import VgpaError
from vgpa_cli.perception.geometry import metric_depth

DETECTORS_DIR = Path("runs/detectors")
"""Where `vgpa detector train` writes its runs (weights in NAME/weights/best.pt)."""

MODEL_CONFIG = "yolo11n.yaml"
"""The architecture: YOLO11 nano, the smallest, built from scratch (no weights)."""


def load_ultralytics(config_dir: Path | None = None):
    """Import ultralytics offline and return its module; a one-line error if not installed."""
    os.environ["YOLO_OFFLINE"] = "1"
    cfg = Path(config_dir or os.environ.get("VGPA_YOLO_CONFIG_DIR", DETECTORS_DIR / ".ultralytics"))
    cfg.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("YOLO_CONFIG_DIR", str(cfg.resolve()))
    try:
        import ultralytics
        from ultralytics.utils import SETTINGS
    except ImportError as e:
        raise VgpaError(
            "the yolo detector needs the optional 'yolo' extra (ultralytics with torch 2.14.1 "
            f"+ torchvision 0.29.1): run `make yolo-setup` and use .venv-yolo/bin/vgpa ({e})"
        ) from None
    if SETTINGS.get("sync", False):
        SETTINGS.update({"sync": False})
    _no_font_fetch()
    return ultralytics


def _no_font_fetch() -> None:
    """ultralytics' dataset check fetches Arial.ttf for plot labels (an HTTP request even with
    YOLO_OFFLINE). We draw no plots, so the check is made a no-op."""
    try:
        import ultralytics.data.utils as data_utils
    except ImportError:  # a future layout: nothing to switch off
        return
    if hasattr(data_utils, "check_font"):
        data_utils.check_font = lambda *args, **kwargs: None


@dataclass(frozen=True)
class TrainResult:
    weights: Path
    """The best checkpoint (by validation fitness), `.../weights/best.pt`."""
    run_dir: Path
    map50: float
    """mAP at IoU 0.5 on the dataset's validation split (both classes)."""
    map50_95: float
    seconds: float
    """Wall-clock training time, validation included."""


def train_detector(data: str | Path, epochs: int, imgsz: int, out: str | Path = DETECTORS_DIR,
                   name: str | None = None, batch: int = 16, seed: int = 0,
                   threads: int | None = None, patience: int = 100,
                   max_minutes: float | None = None) -> TrainResult:
    """Train YOLO11n from scratch on a `vgpa detector dataset` YAML, on the CPU, offline.

    ultralytics prints its own per-epoch progress. `threads` defaults to all CPU cores
    (torch's default); pass 1 to leave a core to someone else. `max_minutes` bounds the wall
    time: ultralytics then re-plans the epoch count (and its learning-rate schedule) after the
    first epoch so that training ends in time, and `epochs` is only an upper bound.
    """
    data = Path(data)
    if not data.is_file():
        raise VgpaError(f"{data}: no such dataset YAML (make one with `vgpa detector dataset`)")
    if epochs < 1 or imgsz < 32:
        raise VgpaError("--epochs must be ≥ 1 and --imgsz ≥ 32")
    load_ultralytics()
    import torch
    from ultralytics import YOLO

    if threads:
        torch.set_num_threads(threads)
    out = Path(out).resolve()
    name = name or time.strftime("yolo11n-%Y%m%d-%H%M%S")
    model = YOLO(MODEL_CONFIG)
    t0 = time.perf_counter()
    model.train(data=str(data.resolve()), epochs=epochs, imgsz=imgsz, batch=batch,
                device="cpu", workers=0, amp=False, plots=False, pretrained=False,
                project=str(out), name=name, exist_ok=True, seed=seed, deterministic=True,
                patience=patience, verbose=True,
                **({"time": max_minutes / 60.0} if max_minutes else {}))
    seconds = time.perf_counter() - t0
    run_dir = Path(model.trainer.save_dir)
    weights = run_dir / "weights" / "best.pt"
    if not weights.is_file():
        weights = run_dir / "weights" / "last.pt"
    metrics = getattr(model.trainer, "metrics", {}) or {}
    return TrainResult(weights=weights, run_dir=run_dir,
                       map50=float(metrics.get("metrics/mAP50(B)", float("nan"))),
                       map50_95=float(metrics.get("metrics/mAP50-95(B)", float("nan"))),
                       seconds=seconds)


def boxes_to_detections(xyxy, classes, scores, names: dict[int, str], width: int,
                        height: int) -> list[tuple[tuple[int, int, int, int], str, float]]:
    """ultralytics' float boxes → (integer pixel box clipped to the image, label, score),
    best score first. x1/y1 are exclusive edges, as in the dataset's labels."""
    out = []
    for (x0, y0, x1, y1), c, s in zip(np.asarray(xyxy, dtype=float).reshape(-1, 4),
                                      np.asarray(classes).reshape(-1),
                                      np.asarray(scores, dtype=float).reshape(-1)):
        bx0 = int(np.clip(np.floor(x0), 0, width - 1))
        by0 = int(np.clip(np.floor(y0), 0, height - 1))
        bx1 = int(np.clip(np.ceil(x1), bx0 + 1, width))
        by1 = int(np.clip(np.ceil(y1), by0 + 1, height))
        out.append(((bx0, by0, bx1, by1), names[int(c)], float(s)))
    out.sort(key=lambda d: -d[2])
    return out


class YoloDetector:
    """A trained YOLO11 behind the `Detector` interface: boxes with a class and score, and
    each box's visible surface pixels found from depth (`box_surface`).

    The model is loaded and warmed up once here, so `detect` times the steady state (the
    first ultralytics call builds its predictor and is several times slower)."""

    name = "yolo"

    def __init__(self, weights: str | Path | None, conf: float = 0.25, iou: float = 0.6,
                 imgsz: int | None = None, warmup: bool = True) -> None:
        if weights is None:
            raise VgpaError("the yolo detector needs --weights FILE (a best.pt written by "
                            "`vgpa detector train`)")
        path = Path(weights)
        if not path.is_file():
            raise VgpaError(f"{path}: no such weights file (train one with `vgpa detector train`)")
        load_ultralytics()
        from ultralytics import YOLO

        try:
            self.model = YOLO(str(path), task="detect")
        except Exception as e:  # a torn or foreign file: say which, in one line
            raise VgpaError(f"{path}: not a YOLO weights file ({type(e).__name__}: {e})") from None
        self.names = {int(k): str(v) for k, v in self.model.names.items()}
        unknown = set(self.names.values()) - {"ripe", "unripe"}
        if unknown:
            raise VgpaError(f"{path}: the model's classes {sorted(self.names.values())} are not "
                            "ripe/unripe (train it on a `vgpa detector dataset`)")
        self.conf, self.iou = conf, iou
        # inference size; None = the frame's own (its longer side). Datasets are rendered at
        # the camera's pixel scale (whole frames or crops of them), so native size is the
        # scale the net learnt fruit at; for the 256-px net on the 320-px camera it also gave
        # the better recall (0.92 against 0.88 on the training suite)
        self.imgsz = imgsz
        if warmup:
            self._predict(np.zeros((240, 320, 3), dtype=np.uint8))

    def _predict(self, bgr: np.ndarray):
        size = self.imgsz or max(bgr.shape[:2])
        return self.model.predict(bgr, imgsz=size, conf=self.conf, iou=self.iou,
                                  device="cpu", verbose=False)[0]

    def detect(self, frame) -> list:
        from vgpa_cli.perception.detection import Detection

        # ultralytics takes numpy images in OpenCV's BGR order (its loaders read with cv2)
        res = self._predict(np.ascontiguousarray(frame.rgb[:, :, ::-1]))
        b = res.boxes
        found = boxes_to_detections(b.xyxy.cpu().numpy(), b.cls.cpu().numpy(),
                                    b.conf.cpu().numpy(), self.names, frame.width, frame.height)
        z = metric_depth(frame.depth, frame.near, frame.far)
        out = []
        for box, label, score in found:
            surface = box_surface(z, box)
            rows, cols = surface if surface is not None else (None, None)
            out.append(Detection(*box, label=label, score=score, rows=rows, cols=cols))
        return out


def box_surface(z: np.ndarray, box, jump: float = 0.006, max_depth: float = 1.0,
                min_pixels: int = 8):
    """The fruit's visible pixels inside a detection box, from metric depth `z` alone.

    A box holds depth layers (surfaces separated by a jump > `jump` m): the fruit, maybe a
    nearer fruit or the cup in front of part of it, the gutter or far background behind. The
    box is the fruit's *visible* extent (that is what the net was trained on), so the fruit is
    the layer whose own bounding box best matches the detection's (IoU); a nearer occluder
    covers only part of it. Taking the nearest depth instead would put a half-hidden fruit
    on its occluder. Returns (rows, cols) or None when no layer is large enough."""
    x0, y0, x1, y1 = box
    sub = z[y0:y1, x0:x1].copy()
    # only the box's inscribed ellipse: the fruit is round, the corners hold its stem and
    # whatever lies beside it
    h, w = sub.shape
    yy, xx = np.mgrid[0:h, 0:w]
    ell = ((xx + 0.5 - w / 2) / (w / 2)) ** 2 + ((yy + 0.5 - h / 2) / (h / 2)) ** 2 <= 1.0
    sub[~ell] = np.inf
    vals = np.sort(sub[sub < max_depth])
    if len(vals) < min_pixels:
        return None
    breaks = np.nonzero(np.diff(vals) > jump)[0]
    lows = np.r_[vals[0], vals[breaks + 1]]
    highs = np.r_[vals[breaks], vals[-1]]
    area = float((x1 - x0) * (y1 - y0))
    best, best_iou = None, 0.0
    for lo, hi in zip(lows, highs):
        rr, cc = np.nonzero((sub >= lo) & (sub <= hi))
        if len(rr) < min_pixels:
            continue
        iou = float((cc.max() + 1 - cc.min()) * (rr.max() + 1 - rr.min())) / area
        if iou > best_iou + 1e-9:  # layers come nearest first: a tie keeps the nearer
            best, best_iou = (rr + y0, cc + x0), iou
    return best
