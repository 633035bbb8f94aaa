"""The RGB-D camera in front of the cluster (ER_TINY_RENDERER, so it runs headless).

PyBullet's matrices are column-major 16-tuples; `Frame` keeps them as given so perception can
invert exactly what rendered the image. Under a camera shift (`CameraShift`, issue 15) the
image comes from a knocked camera while `Frame.view` stays the calibrated view the robot
believes in; `Frame.true_view` then says where the image really came from.
"""

from __future__ import annotations

import dataclasses
import math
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
    true_view: tuple[float, ...] | None = None
    """Under a camera-pose shift, the view matrix that really rendered the image (`view` is
    then the calibrated one perception believes); None when they are the same."""
    true_pose: CameraPose | None = None

    @property
    def render_view(self) -> tuple[float, ...]:
        """The view matrix the image was rendered with: what ground-truth measures (the
        segmentation mask's fruit disks) must project through."""
        return self.view if self.true_view is None else self.true_view

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])


WHITE = (1.0, 1.0, 1.0)
"""TinyRenderer's default light colour."""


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
    # both light arguments every time: TinyRenderer keeps the last colour it was given, so a
    # frame rendered after a coloured one would otherwise stay coloured (white is its default)
    kwargs = {"lightDirection": list(light_direction or cfg.light_direction),
              "lightColor": list(light_color or WHITE)}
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


# ---------------------------------------------------------------------------- domain shift
def knocked_pose(pose: CameraPose, eye_offset, rotation_deg) -> CameraPose:
    """`pose` with its eye moved by `eye_offset` (m, world axes) and turned by
    `rotation_deg` = (pan, tilt, roll) about the camera's own up, right and optical axes."""
    eye = np.asarray(pose.eye, dtype=float)
    fwd = np.asarray(pose.target, dtype=float) - eye
    dist = float(np.linalg.norm(fwd))
    axes = camera_axes(pose)
    pan, tilt, roll = (math.radians(float(a)) for a in rotation_deg)
    turned = axes @ _rot_y(pan) @ _rot_x(tilt) @ _rot_z(roll)
    new_eye = eye + np.asarray(eye_offset, dtype=float)
    new_target = new_eye - dist * turned[:, 2]
    return CameraPose(eye=tuple(float(v) for v in new_eye),
                      target=tuple(float(v) for v in new_target),
                      up=tuple(float(v) for v in turned[:, 1]))


def camera_axes(pose: CameraPose) -> np.ndarray:
    """Columns: the camera's right, up and backward axes in the world (OpenGL's x, y, z)."""
    fwd = np.asarray(pose.target, dtype=float) - np.asarray(pose.eye, dtype=float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(pose.up, dtype=float))
    right /= np.linalg.norm(right)
    return np.column_stack([right, np.cross(right, fwd), -fwd])


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


NO_RETURN = 1.0
"""Depth-buffer value of a pixel the sensor returns no depth for: the far plane, which is
also what the renderer gives where nothing was hit (a real RGB-D sensor reports 0 = invalid
there; in the OpenGL buffer the counterpart of "no return" is the far plane)."""


def noisy_depth(depth: np.ndarray, near: float, far: float, sigma: float, dropout: float,
                rng: np.random.Generator) -> np.ndarray:
    """The depth buffer as a real sensor gives it: metric Gaussian noise of std `sigma` (m) on
    every pixel that saw something, and a share `dropout` of all pixels with no return."""
    d = np.asarray(depth, dtype=np.float64)
    hit = d < NO_RETURN
    out = d.copy()
    if sigma > 0:
        z = far * near / (far - (far - near) * d[hit])
        z = np.clip(z + rng.normal(0.0, sigma, z.shape), near, far)
        out[hit] = (far - far * near / z) / (far - near)
    if dropout > 0:
        out[rng.random(d.shape) < dropout] = NO_RETURN
    return out.astype(np.float32)


@dataclass(frozen=True)
class CameraShift:
    """One trial's sensor under a domain shift (see `vgpa_cli.sim.shift`): the camera knocked
    off its calibrated pose, the light changed, the depth noisy."""

    eye_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The real camera's eye minus the calibrated one (m, world axes)."""
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Pan, tilt, roll of the real camera from the calibrated one (deg, camera axes)."""
    light_direction: tuple[float, float, float] | None = None
    """None: `CameraConfig.light_direction`."""
    light_color: tuple[float, float, float] = WHITE
    depth_sigma: float = 0.0
    """Std of the metric depth noise (m)."""
    depth_dropout: float = 0.0
    """Share of pixels with no depth return."""
    noise_seed: int = 0
    """Frame k's depth noise is drawn from (noise_seed, k): a function of the trial and the
    control step, so an extra render (a GIF, a check) changes no later frame."""

    def render(self, client, cfg: CameraConfig, calibrated: CameraPose, frame_index: int
               ) -> Frame:
        """The frame the knocked camera takes, carrying the calibrated view as `view` (what
        the robot believes) and the real one as `true_view`."""
        knocked = any(self.eye_offset) or any(self.rotation_deg)
        true = (knocked_pose(calibrated, self.eye_offset, self.rotation_deg) if knocked
                else calibrated)
        frame = render(client, cfg, true, self.light_direction, self.light_color)
        depth = frame.depth
        if self.depth_sigma > 0 or self.depth_dropout > 0:
            rng = np.random.default_rng(np.random.SeedSequence([self.noise_seed, frame_index]))
            depth = noisy_depth(depth, cfg.near, cfg.far, self.depth_sigma, self.depth_dropout,
                                rng)
        if not knocked:
            return dataclasses.replace(frame, depth=depth)
        view = client.computeViewMatrix(list(calibrated.eye), list(calibrated.target),
                                        list(calibrated.up))
        return dataclasses.replace(frame, depth=depth, view=tuple(view), pose=calibrated,
                                   true_view=frame.view, true_pose=true)
