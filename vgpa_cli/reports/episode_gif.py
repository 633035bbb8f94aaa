"""An episode as a GIF: one evaluation trial, the robot camera beside a side view, step by step.

The trial is the evaluation protocol's own (`run_trial`, the same reset seed for scene s and
trial k as in Table I), so the GIF shows exactly the trial a table row counts. Rendering only
reads the simulator (no physics step), so it does not change the trial's course.

Each frame: left the robot camera (looking along +y at the cluster: x across the image), right
the side view from +x (y across the image), and a caption with the step, the option running
(push or grasp), the cup's distance from the target and, on the last frame, the outcome. The
last frame is held for a moment so the outcome can be read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from vgpa_cli.envs import rewards as R
from vgpa_cli.evaluation.protocol import Controller, TrialResult, run_trial
from vgpa_cli.scenarios.model import Scenario

CAPTION_PX = 44
"""Height of the two-line caption strip under the two views (px)."""
HOLD_LAST_S = 2.0
"""How long the final frame (with the outcome) stays on screen (s)."""
OPTION_COLOURS = {R.PUSH: (0, 200, 255), R.GRASP: (255, 212, 0)}


@dataclass(frozen=True)
class EpisodeGif:
    path: Path
    frames: int
    result: TrialResult


def _font() -> ImageFont.ImageFont:
    try:  # Pillow ≥ 10.1 ships a scalable default font
        return ImageFont.load_default(size=13)
    except TypeError:  # pragma: no cover - older Pillow: the fixed bitmap font
        return ImageFont.load_default()


def compose_frame(camera_rgb: np.ndarray, side_rgb: np.ndarray, title: str, caption: str,
                  colour: tuple[int, int, int] = (255, 255, 255)) -> Image.Image:
    """The two views side by side (same height) over a caption strip: a white title line,
    then `caption` in `colour`."""
    cam, side = Image.fromarray(np.ascontiguousarray(camera_rgb[..., :3])), \
        Image.fromarray(np.ascontiguousarray(side_rgb[..., :3]))
    h = max(cam.height, side.height)
    img = Image.new("RGB", (cam.width + side.width, h + CAPTION_PX), (24, 24, 24))
    img.paste(cam, (0, 0))
    img.paste(side, (cam.width, 0))
    draw = ImageDraw.Draw(img)
    draw.text((6, h + 4), title, fill=(235, 235, 235), font=_font())
    draw.text((6, h + 23), caption, fill=colour, font=_font())
    return img


def _caption(step: int, env, controller, result: TrialResult | None
             ) -> tuple[str, tuple[int, int, int]]:
    """The state line and its colour: the option's while one runs (a controller of the
    option hierarchy records its options; a scripted or flat one has none), then green or
    red with the outcome."""
    s = env.world_state
    dist_mm = 1000.0 * float(np.linalg.norm(s.ee - s.target.position))
    option = int(env.option) if getattr(controller, "options", None) else None
    running = "" if option is None else ("push · " if option == R.PUSH else "grasp · ")
    text = f"step {step:3d} · {running}cup-target {dist_mm:5.1f} mm"
    if result is None:
        return text, (255, 255, 255) if option is None else OPTION_COLOURS[option]
    if result.success:
        return text + " · HARVESTED", (80, 230, 80)
    return text + f" · FAILED: {result.failure_reason}", (255, 90, 90)


def record_episode_gif(env, controller: Controller, scenario: Scenario, trial: int,
                       out: str | Path, method: str, every: int = 2,
                       fps: float = 10.0) -> EpisodeGif:
    """Run trial `trial` of `controller` on `scenario` in `env` (a harvest env, as the
    evaluation makes it) and write every `every`-th step as a GIF frame at `fps`."""
    if every < 1 or fps <= 0:
        raise ValueError("every must be ≥ 1 and fps > 0")
    base = env.unwrapped
    title = f"{method} · {scenario.id} ({scenario.level}) · trial {trial}"
    frames: list[Image.Image] = []

    def frame(step: int, result: TrialResult | None) -> Image.Image:
        text, colour = _caption(step, base, controller, result)
        return compose_frame(base.world.render_camera().rgb, base.world.render_side().rgb,
                             title, text, colour)

    def grab(step: int) -> None:
        if step % every == 0:
            frames.append(frame(step, None))

    result = run_trial(env, controller, scenario, trial, on_step=grab)
    # the world is still as the last step left it: its frame again, with the outcome
    final = frame(result.steps, result)
    if result.steps % every == 0:
        frames[-1] = final
    else:
        frames.append(final)
    frame_ms = int(round(1000.0 / fps))
    durations = [frame_ms] * (len(frames) - 1) + [max(frame_ms, int(1000 * HOLD_LAST_S))]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(out, save_all=True, append_images=frames[1:], duration=durations, loop=0,
                   optimize=False)
    return EpisodeGif(out, len(frames), result)
