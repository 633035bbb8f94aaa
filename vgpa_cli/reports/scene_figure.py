"""One picture of a scenario: the robot camera's RGB, its depth, and a side view."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from vgpa_cli.config import WorldConfig  # noqa: E402
from vgpa_cli.perception.geometry import metric_depth  # noqa: E402
from vgpa_cli.scenarios.model import Scenario  # noqa: E402
from vgpa_cli.sim.camera import Frame  # noqa: E402
from vgpa_cli.sim.world import World  # noqa: E402

Overlay = Callable[[plt.Axes, Frame, World], None]


def render_scenario_png(scenario: Scenario, out: str | Path, cfg: WorldConfig | None = None,
                        overlay: Overlay | None = None, world: World | None = None) -> Path:
    """Write a 3-panel PNG of `scenario` at rest (or of `world` as it is now)."""
    own = world is None
    w = world or World(cfg)
    try:
        if own:
            w.load(scenario)
        cam, side = w.render_camera(), w.render_side()
        fig, axes = plt.subplots(1, 3, figsize=(13.5, 3.9), dpi=110)
        axes[0].imshow(cam.rgb)
        axes[0].set_title(f"{scenario.id} — robot camera (RGB)")
        if overlay is not None:
            overlay(axes[0], cam, w)
        depth = metric_depth(cam.depth, cam.near, cam.far)
        im = axes[1].imshow(depth, cmap="viridis_r", vmin=float(depth.min()),
                            vmax=min(float(depth.max()), float(depth.min()) + 0.6))
        axes[1].set_title("depth (m)")
        fig.colorbar(im, ax=axes[1], fraction=0.035)
        axes[2].imshow(side.rgb)
        axes[2].set_title(f"side view — {scenario.level}, {len(scenario.obstacles)} obstacle(s)")
        for ax in axes:
            ax.set_xticks([])
            ax.set_yticks([])
        fig.tight_layout()
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out)
        plt.close(fig)
        return out
    finally:
        if own:
            w.close()


def perception_overlay(detector_name: str = "color", weights: str | None = None) -> Overlay:
    """An overlay drawing what the perception pipeline makes of the robot-camera frame:
    boxes and classes, the estimated 3-D centres projected back into the image (a cross), the
    ROI (the cylinder's outline, projected), and the vision-guided option."""
    from matplotlib.patches import Rectangle

    from vgpa_cli.perception.detectors import make_detector
    from vgpa_cli.perception.geometry import world_to_pixels
    from vgpa_cli.perception.pipeline import perceive_frame
    from vgpa_cli.perception.roi import PUSH

    def draw(ax: plt.Axes, frame: Frame, world: World) -> None:
        detector = make_detector(detector_name, world=world, weights=weights)
        fp = perceive_frame(frame, detector, world.cfg.task)
        colours = {"ripe": "#ffd400", "unripe": "#00c8ff"}
        ests = [(fp.target, False)] if fp.target is not None else []
        ests += [(o, k in fp.roi_obstacles) for k, o in enumerate(fp.obstacles)]
        for e, in_roi in ests:  # an obstacle in the ROI gets a dashed box
            x0, y0, x1, y1 = e.box
            ax.add_patch(Rectangle((x0 - 0.5, y0 - 0.5), x1 - x0, y1 - y0, fill=False,
                                   lw=1.2, ec=colours[e.label], ls="-" if not in_roi else "--"))
            rows, cols, _ = world_to_pixels(e.position, frame.view, frame.projection,
                                            frame.width, frame.height)
            ax.plot(cols, rows, "+", color=colours[e.label], ms=7, mew=1.3)
            ax.text(x0, y0 - 2, f"{e.label} {e.score:.2f}", color=colours[e.label],
                    fontsize=6, va="bottom")
        if fp.target is not None:
            _draw_roi(ax, frame, fp.target.position, world)
            option = "push" if fp.option == PUSH else "grasp"
            ax.set_xlabel(f"vision-guided option: {option} — {len(fp.roi_obstacles)} in ROI, "
                          f"occlusion {fp.occlusion_level}, "
                          f"{fp.timings['total_s'] * 1e3:.1f} ms", fontsize=8)
        else:
            ax.set_xlabel("no ripe fruit detected", fontsize=8)

    return draw


def _draw_roi(ax: plt.Axes, frame: Frame, target, world: World) -> None:
    """The ROI cylinder's two rims and its silhouette edges, projected into the image."""
    import numpy as np

    from vgpa_cli.perception.geometry import world_to_pixels

    t = world.cfg.task
    a = np.linspace(0.0, 2.0 * np.pi, 48)
    for dz in (t.roi_above, -t.roi_below):
        ring = np.c_[target[0] + t.roi_radius * np.cos(a), target[1] + t.roi_radius * np.sin(a),
                     np.full_like(a, target[2] + dz)]
        rows, cols, _ = world_to_pixels(ring, frame.view, frame.projection, frame.width,
                                        frame.height)
        ax.plot(cols, rows, color="#ff66cc", lw=0.8)
    for side in (-1.0, 1.0):
        x = target[0] + side * t.roi_radius
        seg = np.array([[x, target[1], target[2] + t.roi_above],
                        [x, target[1], target[2] - t.roi_below]])
        rows, cols, _ = world_to_pixels(seg, frame.view, frame.projection, frame.width,
                                        frame.height)
        ax.plot(cols, rows, color="#ff66cc", lw=0.8)
    ax.set_xlim(-0.5, frame.width - 0.5)
    ax.set_ylim(frame.height - 0.5, -0.5)
