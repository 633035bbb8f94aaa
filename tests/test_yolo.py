"""The YOLO11 detector: dataset export from the simulator (base install), and offline training
and detection (only where the `yolo` extra is installed: `make test` runs this file again in
.venv-yolo, where ultralytics is present)."""

from __future__ import annotations

import importlib.util
import socket
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from vgpa_cli.cli.app import app
from vgpa_cli.errors import VgpaError
from vgpa_cli.perception.dataset import CLASSES, export_dataset, visible_box, yolo_line
from vgpa_cli.perception.geometry import focal_px, metric_depth, world_to_pixels
from vgpa_cli.perception.yolo import boxes_to_detections
from vgpa_cli.scenarios.io import write_scenario

W, H = 320, 240


# --------------------------------------------------------------------------- label geometry
def test_yolo_line_normalises_a_box():
    # box columns 120..159, rows 80..139 on 320×240: centre (140, 110), size 40×60
    # → 140/320 = 0.4375, 110/240 = 0.458333, 40/320 = 0.125, 60/240 = 0.25
    assert yolo_line(1, (120, 80, 160, 140), W, H) == "1 0.437500 0.458333 0.125000 0.250000"


def test_visible_box_cuts_the_stem_off_the_fruit():
    # a fruit disk of radius 5 px about pixel (row 20, col 20): rows and columns 15..25, and a
    # 1-px stem in column 20 from row 0 down into it
    yy, xx = np.mgrid[0:40, 0:40]
    mask = (xx - 20) ** 2 + (yy - 20) ** 2 <= 25
    mask[0:20, 20] = True
    box, n = visible_box(mask, (20.0, 20.0), 5.0, margin=1.5)
    # the cut keeps pixel centres within 6.5 px: the stem's row 14 (6 px up) stays, row 13
    # (7 px) goes; the disk spans columns 15..25 and rows 15..25 (x1, y1 exclusive: 26)
    assert box == (15, 14, 26, 26)
    assert n == int(mask[15:26, 15:26].sum()) + 1
    ys, _ = np.nonzero(mask)
    assert ys.min() == 0  # without the cut the box would reach the gutter


def test_crop_around_keeps_the_fruit_in_the_window():
    from vgpa_cli.perception.dataset import crop_around

    rng = np.random.default_rng(0)
    labels = [(0, (100, 100, 120, 120)), (1, (150, 110, 170, 130))]
    for _ in range(20):
        # the fruit span x 100..170, y 100..130: an 80×80 window holding them starts at
        # x0 ∈ [170 − 80, 100] = [90, 100] and y0 ∈ [130 − 80, 100] = [50, 100]
        x0, y0, out = crop_around(labels, W, H, (80, 80), rng)
        assert 90 <= x0 <= 100 and 50 <= y0 <= 100
        assert out == [(0, (100 - x0, 100 - y0, 120 - x0, 120 - y0)),
                       (1, (150 - x0, 110 - y0, 170 - x0, 130 - y0))]
    # a 100×100 box in a 50×50 window is at most a quarter inside: below the 50 % kept
    assert crop_around([(0, (0, 0, 100, 100))], W, H, (50, 50), rng)[2] == []


# --------------------------------------------------------------------------- export
@pytest.fixture(scope="module")
def small_suite(tmp_path_factory, suites):
    folder = tmp_path_factory.mktemp("suite")
    for level in ("slight", "moderate", "dense"):  # one training scene per level (a dataset
        # of held-out scenes is refused: the detector must not learn the test suite)
        write_scenario(next(s for s in suites["train"] if s.level == level), folder)
    return folder


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory, small_suite):
    out = tmp_path_factory.mktemp("ds")
    return out, export_dataset(small_suite, out, images=8, seed=3)


def test_export_writes_a_yolo_dataset(small_dataset):
    out, manifest = small_dataset
    assert manifest["classes"] == ["ripe", "unripe"] == list(CLASSES)
    yaml = (out / "data.yaml").read_text()
    assert "train: images/train" in yaml and "val: images/val" in yaml
    assert "  0: ripe" in yaml and "  1: unripe" in yaml
    # 3 scenarios, 20 % held out → 1 validation scenario; 8 images shared 1:2 → 3 val, 5 train
    assert len(manifest["val_scenarios"]) == 1 and len(manifest["train_scenarios"]) == 2
    assert not set(manifest["val_scenarios"]) & set(manifest["train_scenarios"])
    for split, n in (("train", 5), ("val", 3)):
        pngs = sorted((out / "images" / split).glob("*.png"))
        assert len(pngs) == n
        for png in pngs:
            lines = (out / "labels" / split / f"{png.stem}.txt").read_text().splitlines()
            for line in lines:
                c, *xywh = line.split()
                assert c in ("0", "1")
                assert all(0.0 <= float(v) <= 1.0 for v in xywh)
    total = sum(manifest["boxes"][s][c] for s in ("train", "val") for c in CLASSES)
    assert total == sum(r["boxes"] for r in manifest["records"]) > 8  # several fruit a scene


def test_labels_sit_on_the_fruit(small_suite, tmp_path):
    """Each ripe box holds the target's projected centre, its size near the sphere's."""
    from vgpa_cli.perception import dataset as ds
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.sim.world import World

    rng = np.random.default_rng(0)
    rnd = ds.Randomisation()
    world = World()
    try:
        seen = 0
        for scenario in load_suite(small_suite):
            scene, _ = ds.randomised_scene(scenario, rng, rnd)
            world.load(scene)
            frame = world.render_camera()
            target = world.state().target
            rows, cols, d = world_to_pixels(target.position, frame.view, frame.projection,
                                            frame.width, frame.height)
            v, u = float(rows[0]), float(cols[0])
            z = float(metric_depth(d[0], frame.near, frame.far))
            r_px = focal_px(frame.projection, frame.height) * target.radius / z  # ≈ 11 px
            for c, (x0, y0, x1, y1) in ds.frame_labels(world, frame):
                if c == 0 and (x1 - x0) > r_px:  # the target, not hidden behind the cup
                    seen += 1
                    assert x0 <= u <= x1 and y0 <= v <= y1
                    assert (x1 - x0) <= 2 * r_px + 3 and (y1 - y0) <= 2 * r_px + 3
        assert seen >= 2
    finally:
        world.close()


def test_export_is_deterministic_in_its_seed(small_suite, small_dataset, tmp_path):
    out, _ = small_dataset
    again = export_dataset(small_suite, tmp_path / "a", images=8, seed=3)
    other = export_dataset(small_suite, tmp_path / "b", images=8, seed=4)

    def labels(folder):
        return [p.read_text() for p in sorted(Path(folder).glob("labels/*/*.txt"))]

    assert labels(out) == labels(tmp_path / "a")
    assert labels(out) != labels(tmp_path / "b")
    assert again["records"][0]["cup"] != other["records"][0]["cup"]


def test_export_crops_at_the_camera_scale(small_suite, tmp_path):
    from PIL import Image

    m = export_dataset(small_suite, tmp_path, images=3, seed=1, crop=(96, 96))
    assert m["crop"] == [96, 96]
    for png in tmp_path.glob("images/*/*.png"):
        assert Image.open(png).size == (96, 96)
        text = (tmp_path / "labels" / png.parent.name / f"{png.stem}.txt").read_text()
        assert text.strip(), "a window around the fruit holds fruit"
        for line in text.splitlines():
            assert all(0.0 <= float(v) <= 1.0 for v in line.split()[1:])


def test_export_rejects_bad_input(small_suite, tmp_path):
    with pytest.raises(VgpaError, match="at least 2"):
        export_dataset(small_suite, tmp_path, images=1)
    with pytest.raises(VgpaError, match="val-fraction"):
        export_dataset(small_suite, tmp_path, images=4, val_fraction=1.0)


def test_cli_dataset_and_its_errors(small_suite, tmp_path):
    runner = CliRunner()
    r = runner.invoke(app, ["detector", "dataset", "--suite", str(small_suite), "--out",
                            str(tmp_path / "d"), "--images", "3"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "d" / "data.yaml").is_file()
    assert len(list((tmp_path / "d").glob("images/*/*.png"))) == 3
    r = runner.invoke(app, ["detector", "dataset", "--suite", str(tmp_path / "none"), "--out",
                            str(tmp_path / "e"), "--images", "3"])
    assert r.exit_code == 2 and "no such scenario suite" in r.output
    r = runner.invoke(app, ["detector", "train", "--data", str(tmp_path / "none.yaml")])
    assert r.exit_code == 2 and r.output.startswith("error:") and "no such dataset YAML" in r.output
    if importlib.util.find_spec("ultralytics") is None:  # the base install: say what to install
        r = runner.invoke(app, ["detector", "train", "--data", str(tmp_path / "d" / "data.yaml")])
        assert r.exit_code == 2 and "'yolo' extra" in r.output and "make yolo-setup" in r.output


# --------------------------------------------------------------------------- detections
def test_boxes_to_detections_rounds_outwards_clips_and_sorts():
    names = {0: "ripe", 1: "unripe"}
    xyxy = [[10.2, 20.7, 30.1, 40.0], [-5.0, -3.0, 400.0, 300.0]]
    out = boxes_to_detections(xyxy, [1, 0], [0.4, 0.9], names, W, H)
    assert out == [((0, 0, 320, 240), "ripe", pytest.approx(0.9)),
                   ((10, 20, 31, 40), "unripe", pytest.approx(0.4))]


def test_box_surface_picks_the_fruit_not_its_occluder():
    from vgpa_cli.perception.yolo import box_surface

    z = np.full((40, 40), 2.0)  # far background
    z[10:30, 10:30] = 0.32      # the detected fruit's visible extent: the 20×20 box
    z[10:30, 10:16] = 0.30      # a nearer fruit in front of its left 6 columns (20 mm nearer)
    rows, cols = box_surface(z, (10, 10, 30, 30))
    # layers: 0.30 m spans columns 10..15 (bbox ≤ 6×20 → ≤ 0.3 of the box), 0.32 m 16..29
    # (14×20 → 0.7): the fruit is the 0.32 m layer; the nearest depth would be the occluder
    assert cols.min() == 16 and cols.max() == 29
    assert np.allclose(z[rows, cols], 0.32)
    assert box_surface(np.full((40, 40), 2.0), (10, 10, 30, 30)) is None  # only background


def test_yolo_detector_needs_weights(tmp_path):
    from vgpa_cli.perception.yolo import YoloDetector

    with pytest.raises(VgpaError, match="needs --weights"):
        YoloDetector(None)
    with pytest.raises(VgpaError, match="no such weights file"):
        YoloDetector(tmp_path / "missing.pt")


# --------------------------------------------------------------------------- the extra
@pytest.fixture
def no_network(monkeypatch):
    """Any connection attempt or DNS look-up fails and is recorded."""
    attempts: list = []

    def refuse(*args, **kwargs):
        attempts.append(args[1:] if args else kwargs)
        raise OSError("network disabled in this test")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", refuse)
    return attempts


def test_train_one_epoch_offline_and_detect(small_suite, small_dataset, tmp_path, no_network,
                                            monkeypatch):
    # importorskip imports ultralytics: offline first, as vgpa's own loader does
    monkeypatch.setenv("YOLO_OFFLINE", "1")
    monkeypatch.setenv("VGPA_YOLO_CONFIG_DIR", str(tmp_path / "cfg"))
    pytest.importorskip("ultralytics", reason="the yolo extra (make yolo-setup) is not installed")
    from vgpa_cli.perception.detectors import make_detector
    from vgpa_cli.perception.yolo import train_detector
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.sim.world import World

    out, _ = small_dataset
    r = train_detector(out / "data.yaml", epochs=1, imgsz=160, out=tmp_path / "runs",
                       name="tiny", batch=4, threads=1)
    assert r.weights.is_file() and r.weights.parent == tmp_path / "runs" / "tiny" / "weights"
    assert 0.0 <= r.map50 <= 1.0
    assert no_network == [], f"training tried the network: {no_network}"

    det = make_detector("yolo", weights=str(r.weights))
    assert det.name == "yolo" and det.imgsz is None  # predicts at the frame's own size
    det.conf = 0.0  # one epoch has learnt little: take every box so their form is checked
    world = World()
    try:
        world.load(load_suite(small_suite)[0])
        frame = world.render_camera()
    finally:
        world.close()
    found = det.detect(frame)
    assert found, "an untrained net still proposes boxes at confidence 0"
    for d in found:
        assert d.label in ("ripe", "unripe") and 0.0 <= d.score <= 1.0
        assert 0 <= d.x0 < d.x1 <= frame.width and 0 <= d.y0 < d.y1 <= frame.height
        if d.rows is not None:  # its surface, found in the box from depth
            assert len(d.rows) == len(d.cols) >= 8
            assert (d.y0 <= d.rows).all() and (d.rows < d.y1).all()
            assert (d.x0 <= d.cols).all() and (d.cols < d.x1).all()
    assert [d.score for d in found] == sorted((d.score for d in found), reverse=True)
    assert no_network == []
