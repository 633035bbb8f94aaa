"""`vgpa detector`: the YOLO11 fruit detector — a dataset rendered from the simulator, training.

Examples:
    vgpa detector dataset --suite scenarios/train --out runs/datasets/fruit --images 1200
    .venv-yolo/bin/vgpa detector train --data runs/datasets/fruit/data.yaml --epochs 30 --imgsz 320
    vgpa eval --detector yolo --weights runs/detectors/yolo11n-fruit/weights/best.pt ...

`dataset` runs in the base install; `train` and `--detector yolo` need the optional `yolo`
extra (ultralytics; `make yolo-setup` makes it in .venv-yolo).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from vgpa_cli.cli._common import console
from vgpa_cli.paths import check_out_dir

app = typer.Typer(help="The YOLO11 fruit detector: render a dataset, train offline.",
                  no_args_is_help=True,
                  rich_markup_mode="markdown")


@app.command("dataset")
def dataset(
    suite: Annotated[Path, typer.Option("--suite", help="Scenario suite to render scenes from "
                                        "(the training suite: one holding scenarios of the "
                                        "held-out test split is refused).")],
    out: Annotated[Path, typer.Option("--out", help="Folder to write the YOLO dataset into.")],
    images: Annotated[int, typer.Option("--images", min=2, help="Number of images to render.")],
    seed: Annotated[int, typer.Option("--seed", min=0, help="Same seed, same dataset.")] = 0,
    val_fraction: Annotated[float, typer.Option(
        "--val-fraction", help="Share of the suite's scenarios held out for validation.")] = 0.2,
    crop: Annotated[int | None, typer.Option(
        "--crop", min=32, help="Write CROP×CROP windows around the fruit at the camera's pixel "
        "scale instead of whole frames (train with --imgsz CROP: cheaper per image).")] = None,
) -> None:
    """Render randomised scenes (cup pose, fruit sizes, stems swung, camera, light) and write
    YOLO labels from the simulator's segmentation mask; classes ripe (0) and unripe (1).

    Example: vgpa detector dataset --suite scenarios/train --out runs/datasets/fruit --images 1200
    """
    from vgpa_cli.perception.dataset import export_dataset
    from vgpa_cli.scenarios.io import load_suite
    from vgpa_cli.suites import check_training_suite

    check_training_suite(load_suite(suite), suite)  # a detector trained on test scenes leaks
    check_out_dir(out)

    with Progress(TextColumn("rendering"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=console) as bar:
        task = bar.add_task("render", total=images)
        manifest = export_dataset(suite, out, images, seed=seed, val_fraction=val_fraction,
                                  on_image=lambda k: bar.update(task, completed=k),
                                  crop=(crop, crop) if crop else None)
    b = manifest["boxes"]
    console.print(
        f"wrote {images} images to {out}/ — train: {b['train']['ripe']} ripe, "
        f"{b['train']['unripe']} unripe boxes; val ({len(manifest['val_scenarios'])} held-out "
        f"scenarios): {b['val']['ripe']} ripe, {b['val']['unripe']} unripe")
    console.print(f"data YAML: {manifest['data_yaml']}")


@app.command("train")
def train(
    data: Annotated[Path, typer.Option("--data", help="data.yaml written by `vgpa detector dataset`.")],
    epochs: Annotated[int, typer.Option("--epochs", min=1, help="Training epochs.")] = 30,
    imgsz: Annotated[int, typer.Option("--imgsz", min=32, help="Training image size (px); "
                                       "the camera renders 320 wide.")] = 320,
    batch: Annotated[int, typer.Option("--batch", min=1, help="Images per batch.")] = 16,
    name: Annotated[str | None, typer.Option("--name", help="Run name under --out "
                                             "(default yolo11n-DATE-TIME).")] = None,
    out: Annotated[Path, typer.Option("--out", help="Where training runs go.")]
    = Path("runs/detectors"),
    threads: Annotated[int, typer.Option("--threads", min=1, help="CPU threads for torch (1: "
                                         "measured as fast as 2 here, and leaves a core free).")]
    = 1,
    max_minutes: Annotated[float | None, typer.Option(
        "--max-minutes", min=0.1, help="Wall-time bound; ultralytics re-plans the epochs to "
        "end in time (--epochs is then an upper bound).")] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Training seed.")] = 0,
) -> None:
    """Train YOLO11n from yolo11n.yaml (no pretrained weights), fully offline, on the CPU;
    ultralytics prints its own per-epoch progress. Weights: OUT/NAME/weights/best.pt.

    Example: vgpa detector train --data runs/datasets/fruit/data.yaml --epochs 30 --imgsz 320
    """
    check_out_dir(out)  # (--data: train_detector says what a missing dataset YAML is)
    from vgpa_cli.perception.yolo import train_detector

    r = train_detector(data, epochs, imgsz, out=out, name=name, batch=batch, seed=seed,
                       threads=threads, max_minutes=max_minutes)
    console.print(f"weights: {r.weights}")
    console.print(f"validation mAP50 {r.map50:.3f}, mAP50-95 {r.map50_95:.3f}; "
                  f"trained in {r.seconds / 60:.1f} min")
