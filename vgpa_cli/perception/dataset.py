"""Export a YOLO-format detection dataset rendered from scenario suites.

Each image is one scenario rendered by the robot camera with the scene randomised the way the
detector will meet it in a trial: the cup anywhere from its start below the cluster up to the
target (it occludes and is seen at every height), fruit a little larger or smaller than the
suite drew them, stems swung as if pushed, the camera a few millimetres off its mount and the
light from another side and of another colour. Labels come from the simulator's segmentation
mask, so they are exact: one box per fruit around its *visible* pixels (what a detector can
see), class 0 = `ripe` (the target), 1 = `unripe` (the obstacles).

A fruit's link carries two visual shapes, the sphere and its stem, so its segmentation mask
includes the stem. The mask is cut to the sphere's projected disk before the box is taken;
otherwise every box would reach up to the gutter.

Layout written (what `ultralytics` reads):

    OUT/images/{train,val}/NAME.png   OUT/labels/{train,val}/NAME.txt   OUT/data.yaml
    OUT/manifest.json                  (seed, suite, and each image's scene and randomisation)

The validation split holds whole scenarios out (none of its scenes is in train), so its mAP50
is measured on scenes the detector never saw.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vgpa_cli.errors import VgpaError
from vgpa_cli.perception.geometry import focal_px, metric_depth, world_to_pixels
from vgpa_cli.scenarios.io import load_suite
from vgpa_cli.scenarios.model import GripperStart, Scenario
from vgpa_cli.sim.camera import CameraPose, Frame
from vgpa_cli.sim.fruit import FRUIT_LINK, fruit_position
from vgpa_cli.sim.world import World

CLASSES: tuple[str, ...] = ("ripe", "unripe")
"""YOLO class ids: the index in this tuple."""


@dataclass(frozen=True)
class Randomisation:
    """How far each rendered scene departs from the scenario as written."""

    size_scale: tuple[float, float] = (0.85, 1.15)
    """Each fruit's diameter is multiplied by a draw from this range."""
    stem_swing_rad: float = 0.35
    """Each stem hinge is swung by up to ± this (rad), as a pushed fruit hangs (0.35 rad on a
    10 cm stem is 34 mm aside)."""
    cup_lateral: float = 0.06
    """The cup's axis is placed up to ± this from the target in x and y (m)."""
    cup_height: tuple[float, float] = (-0.22, 0.0)
    """The cup's end-effector point is placed this far below (−) the target (m): from its
    start pose up to swallowing the target."""
    cup_tilt_deg: float = 20.0
    """Cup roll and pitch up to ± this (deg)."""
    camera_jitter: float = 0.01
    """The camera eye moves up to ± this per axis, its look-at point half that (m)."""
    light_colour: tuple[float, float] = (0.55, 1.25)
    """Each channel of the light colour is drawn from this range."""
    min_pixels: int = 12
    """A fruit with fewer visible pixels is not labelled: too little for anyone to see."""


# ---------------------------------------------------------------------------- labels
def visible_box(mask: np.ndarray, centre_rc, radius_px: float, margin: float = 1.5):
    """Bounding box (x0, y0, x1, y1; x1/y1 exclusive) of the mask pixels whose centres lie
    within `radius_px + margin` of `centre_rc` (row, column; pixel i's centre is at i), and
    how many there are; (None, 0) if none."""
    ys, xs = np.nonzero(mask)
    r0, c0 = centre_rc
    inside = (xs - c0) ** 2 + (ys - r0) ** 2 <= (radius_px + margin) ** 2
    xs, ys = xs[inside], ys[inside]
    if len(xs) == 0:
        return None, 0
    return (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1), int(len(xs))


def yolo_line(class_id: int, box, width: int, height: int) -> str:
    """One YOLO label line: class, centre x, centre y, width, height, all normalised."""
    x0, y0, x1, y1 = box
    return (f"{class_id} {(x0 + x1) / 2 / width:.6f} {(y0 + y1) / 2 / height:.6f} "
            f"{(x1 - x0) / width:.6f} {(y1 - y0) / height:.6f}")


def frame_labels(world: World, frame: Frame, min_pixels: int = 12) -> list[tuple[int, tuple]]:
    """(class id, visible box) of every fruit in `frame`, from its segmentation mask cut to
    the sphere's projected disk (the stem shares the fruit's link and would stretch the box)."""
    labels = world.fruit_uid_labels()
    f_px = focal_px(frame.projection, frame.height)
    out = []
    for fruit in world.fruits:
        rows, cols, d = world_to_pixels(fruit_position(world.client, fruit), frame.view,
                                        frame.projection, frame.width, frame.height)
        z = float(metric_depth(d[0], frame.near, frame.far))
        if z <= 0:
            continue
        mask = frame.segmentation == fruit.uid + ((FRUIT_LINK + 1) << 24)
        box, n = visible_box(mask, (float(rows[0]), float(cols[0])), f_px * fruit.radius / z)
        if box is not None and n >= min_pixels:
            out.append((CLASSES.index(labels[fruit.uid]), box))
    return out


def crop_around(labels, width: int, height: int, crop: tuple[int, int],
                rng: np.random.Generator, keep: float = 0.5):
    """A random `crop` (w, h) window of the frame that holds as much of the labelled fruit as
    fits, and the labels in its coordinates: boxes clipped to it, a box kept only if at least
    `keep` of its area is inside. Returns (x0, y0, labels)."""
    cw, ch = min(crop[0], width), min(crop[1], height)
    if labels:
        ux0 = min(b[0] for _, b in labels)
        uy0 = min(b[1] for _, b in labels)
        ux1 = max(b[2] for _, b in labels)
        uy1 = max(b[3] for _, b in labels)
    else:
        ux0, uy0, ux1, uy1 = 0, 0, width, height

    def start(lo, hi, size, full):
        # windows that hold [lo, hi); if none can, those holding its centre
        a, b = max(0, hi - size), min(full - size, lo)
        if a > b:
            mid = (lo + hi) // 2
            a, b = max(0, mid - size + 1), min(full - size, mid)
        return int(rng.integers(a, b + 1))

    x0, y0 = start(ux0, ux1, cw, width), start(uy0, uy1, ch, height)
    out = []
    for c, (bx0, by0, bx1, by1) in labels:
        cx0, cy0 = max(bx0, x0), max(by0, y0)
        cx1, cy1 = min(bx1, x0 + cw), min(by1, y0 + ch)
        if cx1 <= cx0 or cy1 <= cy0:
            continue
        if (cx1 - cx0) * (cy1 - cy0) >= keep * (bx1 - bx0) * (by1 - by0):
            out.append((c, (cx0 - x0, cy0 - y0, cx1 - x0, cy1 - y0)))
    return x0, y0, out


# ---------------------------------------------------------------------------- scenes
def randomised_scene(scenario: Scenario, rng: np.random.Generator,
                     rnd: Randomisation) -> tuple[Scenario, dict]:
    """The scenario with fruit sizes and the cup's pose drawn; returns it and the draw."""
    def resize(spec):
        return dataclasses.replace(spec, diameter=spec.diameter * rng.uniform(*rnd.size_scale))

    target = resize(scenario.target)
    obstacles = tuple(resize(o) for o in scenario.obstacles)
    t = np.asarray(target.rest_position)
    cup = t + np.array([rng.uniform(-rnd.cup_lateral, rnd.cup_lateral),
                        rng.uniform(-rnd.cup_lateral, rnd.cup_lateral),
                        rng.uniform(*rnd.cup_height)])
    tilt = math.radians(rnd.cup_tilt_deg)
    start = GripperStart(position=tuple(float(c) for c in cup),
                         roll=float(rng.uniform(-tilt, tilt)),
                         pitch=float(rng.uniform(-tilt, tilt)))
    scene = dataclasses.replace(scenario, target=target, obstacles=obstacles,
                                gripper_start=start)
    return scene, {"cup": [round(c, 4) for c in cup], "roll": round(start.roll, 4),
                   "pitch": round(start.pitch, 4)}


def swing_stems(world: World, rng: np.random.Generator, max_angle: float) -> None:
    """Pose each stem at a random swing for the picture (no physics step is taken: this is a
    rendered scene, not a trial, so it does not break the "pushed only by contact" rule)."""
    for fruit in world.fruits:
        for joint in (0, 1):
            world.client.resetJointState(fruit.uid, joint, float(rng.uniform(-max_angle,
                                                                              max_angle)))


def camera_and_light(world: World, rng: np.random.Generator, rnd: Randomisation):
    base = world.camera_pose()
    j = rnd.camera_jitter
    eye = np.asarray(base.eye) + rng.uniform(-j, j, 3)
    look = np.asarray(base.target) + rng.uniform(-j / 2, j / 2, 3)
    pose = CameraPose(eye=tuple(float(v) for v in eye), target=tuple(float(v) for v in look))
    # light from the camera's half-space (−y), any height and side: shading changes, the fruit
    # never goes fully dark
    direction = [float(rng.uniform(-1, 1)), float(rng.uniform(-1.0, -0.2)),
                 float(rng.uniform(-0.5, 1.0))]
    colour = [float(rng.uniform(*rnd.light_colour)) for _ in range(3)]
    return pose, direction, colour


# ---------------------------------------------------------------------------- export
def _split(scenarios: list[Scenario], val_fraction: float, rng) -> tuple[list, list]:
    if len(scenarios) < 2:
        raise VgpaError("a dataset needs at least 2 scenarios (one for validation)")
    order = rng.permutation(len(scenarios))
    n_val = min(len(scenarios) - 1, max(1, int(round(val_fraction * len(scenarios)))))
    # kept in the drawn order, so a small export still mixes the occlusion levels
    val = [scenarios[i] for i in order[:n_val]]
    train = [scenarios[i] for i in order[n_val:]]
    return train, val


def write_data_yaml(out: Path) -> Path:
    """The dataset YAML ultralytics reads (written by hand: the base install has no PyYAML)."""
    names = "\n".join(f"  {i}: {n}" for i, n in enumerate(CLASSES))
    path = out / "data.yaml"
    path.write_text(f"# vgpa detector dataset (vgpa detector dataset)\npath: {out.resolve()}\n"
                    f"train: images/train\nval: images/val\nnames:\n{names}\n", encoding="utf-8")
    return path


def export_dataset(suite: str | Path, out: str | Path, images: int, seed: int = 0,
                   val_fraction: float = 0.2, rnd: Randomisation | None = None,
                   on_image: Callable[[int], None] | None = None,
                   crop: tuple[int, int] | None = None) -> dict:
    """Render `images` randomised scenes from `suite` into a YOLO dataset at `out`.

    Images are shared between the splits in proportion to their scenarios; scenes cycle
    through each split's scenarios so every one is used. Returns the manifest (also written
    to OUT/manifest.json). Deterministic in `seed`.

    `crop` (w, h) writes a window of each frame around its fruit instead of the whole frame,
    at the camera's own pixel scale: training at imgsz = w then costs (w/320)² of a full frame
    per image, and the detector still runs on whole frames at their native size.
    """
    if images < 2:
        raise VgpaError("--images must be at least 2 (train and validation each need one)")
    if not 0.0 < val_fraction < 1.0:
        raise VgpaError("--val-fraction must lie strictly between 0 and 1")
    rnd = rnd or Randomisation()
    out = Path(out)
    rng = np.random.default_rng(seed)
    train, val = _split(load_suite(suite), val_fraction, rng)
    n_val = min(images - 1, max(1, int(round(images * len(val) / (len(train) + len(val))))))
    plan = [("train", train[i % len(train)]) for i in range(images - n_val)]
    plan += [("val", val[i % len(val)]) for i in range(n_val)]
    for split in ("train", "val"):
        for kind in ("images", "labels"):
            folder = out / kind / split
            folder.mkdir(parents=True, exist_ok=True)
            for old in folder.iterdir():  # a stale image of an earlier export must not stay
                if old.suffix in (".png", ".txt", ".cache"):
                    old.unlink()
    from PIL import Image

    world = World()
    records, counts = [], {"train": [0, 0], "val": [0, 0]}
    try:
        for k, (split, scenario) in enumerate(plan):
            scene, draw = randomised_scene(scenario, rng, rnd)
            world.load(scene)
            swing_stems(world, rng, rnd.stem_swing_rad)
            pose, direction, colour = camera_and_light(world, rng, rnd)
            frame = world.render_camera(pose, light_direction=direction, light_color=colour)
            labels = frame_labels(world, frame, rnd.min_pixels)
            name = f"{k:05d}-{scenario.id}"
            rgb, w, h = frame.rgb, frame.width, frame.height
            if crop:
                x0, y0, labels = crop_around(labels, w, h, crop, rng)
                w, h = min(crop[0], w), min(crop[1], h)
                rgb = rgb[y0:y0 + h, x0:x0 + w]
            Image.fromarray(rgb).save(out / "images" / split / f"{name}.png")
            lines = [yolo_line(c, b, w, h) for c, b in labels]
            (out / "labels" / split / f"{name}.txt").write_text(
                "".join(line + "\n" for line in lines), encoding="utf-8")
            for c, _ in labels:
                counts[split][c] += 1
            records.append({"image": f"images/{split}/{name}.png", "scenario": scenario.id,
                            "split": split, **draw, "light_direction": direction,
                            "light_color": colour, "boxes": len(labels)})
            if on_image:
                on_image(k + 1)
    finally:
        world.close()
    manifest = {
        "suite": str(suite), "seed": seed, "images": images, "classes": list(CLASSES),
        "train_scenarios": [s.id for s in train], "val_scenarios": [s.id for s in val],
        "boxes": {split: dict(zip(CLASSES, c)) for split, c in counts.items()},
        "randomisation": dataclasses.asdict(rnd), "records": records,
        "crop": list(crop) if crop else None,
        "data_yaml": str(write_data_yaml(out)),
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1), encoding="utf-8")
    return manifest
