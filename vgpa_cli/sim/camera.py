"""The RGB-D camera in front of the cluster (ER_TINY_RENDERER, so it runs headless).

PyBullet's matrices are column-major 16-tuples; `Frame` keeps them as given so perception can
invert exactly what rendered the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgpa_cli.config import CameraConfig


@dataclass(frozen=True)
class CameraPose:
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)


@dataclass
class Frame:
    """One rendered frame and the matrices that made it."""

    rgb: np.ndarray
    """H×W×3 uint8."""
    depth: np.ndarray
    """H×W float32 OpenGL depth buffer in [0, 1] (not metric; see perception.geometry)."""
    segmentation: np.ndarray
    """H×W int32: body uid + ((link + 1) << 24), −1 for background."""
    view: tuple[float, ...]
    """Column-major 4×4 view matrix."""
    projection: tuple[float, ...]
    """Column-major 4×4 projection matrix."""
    near: float
    far: float
    pose: CameraPose

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])


def camera_pose_for(cfg: CameraConfig, look_at) -> CameraPose:
    """The camera placed at `cfg.offset` from the point it looks at."""
    t = np.asarray(look_at, dtype=float)
    eye = t + np.asarray(cfg.offset, dtype=float)
    return CameraPose(eye=tuple(float(v) for v in eye), target=tuple(float(v) for v in t))


def render(client, cfg: CameraConfig, pose: CameraPose, light_direction=None,
           light_color=None) -> Frame:
    view = client.computeViewMatrix(list(pose.eye), list(pose.target), list(pose.up))
    proj = client.computeProjectionMatrixFOV(
        fov=cfg.fov_deg, aspect=cfg.width / cfg.height, nearVal=cfg.near, farVal=cfg.far
    )
    kwargs = {}
    kwargs["lightDirection"] = list(light_direction or cfg.light_direction)
    if light_color is not None:
        kwargs["lightColor"] = list(light_color)
    w, h, rgba, depth, seg = client.getCameraImage(
        cfg.width, cfg.height, viewMatrix=view, projectionMatrix=proj,
        renderer=client.ER_TINY_RENDERER,
        flags=client.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, **kwargs,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
    return Frame(
        rgb=rgb,
        depth=np.asarray(depth, dtype=np.float32).reshape(h, w),
        segmentation=np.asarray(seg, dtype=np.int32).reshape(h, w),
        view=tuple(view), projection=tuple(proj), near=cfg.near, far=cfg.far, pose=pose,
    )
