"""Camera geometry: metric depth and pixel ↔ world through PyBullet's own matrices.

PyBullet hands the view and projection matrices over as column-major 16-tuples; a row-major
numpy matrix is `np.reshape(m, (4, 4)).T`. A pixel (row v, column u) with depth-buffer value d
sits in normalised device coordinates at x = 2u/W − 1, y = 2(H − 1 − v)/H − 1, z = 2d − 1:
the TinyRenderer rasterises bottom-up at pixel corners, not centres, then flips the rows
(measured: the pixel-centre convention put every fruit 0.7 mm off in x and in z, i.e. half a
pixel at 0.3 m). The inverse of P·V takes the point back to the world. Everything here is
vectorised over pixels.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def metric_depth(depth_buffer, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer d ∈ [0, 1] → distance along the optical axis (m):
    z = far·near / (far − (far − near)·d)."""
    d = np.asarray(depth_buffer, dtype=np.float64)
    return far * near / (far - (far - near) * d)


def gl_matrix(m) -> np.ndarray:
    """A PyBullet column-major 16-tuple as a row-major 4×4 array."""
    return np.asarray(m, dtype=np.float64).reshape(4, 4).T


@lru_cache(maxsize=64)
def _inverse_pv(view: tuple[float, ...], projection: tuple[float, ...]) -> np.ndarray:
    # cached: the robot camera does not move within a trial, so one inverse serves all frames
    return np.linalg.inv(gl_matrix(projection) @ gl_matrix(view))


def pixels_to_world(rows, cols, depth_buffer_values, view, projection, width: int,
                    height: int) -> np.ndarray:
    """Back-project pixels (row, column, depth-buffer value) to world points (N, 3)."""
    rows = np.asarray(rows, dtype=np.float64)
    cols = np.asarray(cols, dtype=np.float64)
    d = np.asarray(depth_buffer_values, dtype=np.float64)
    ndc = np.stack([2.0 * cols / width - 1.0, 1.0 - 2.0 * (rows + 1.0) / height,
                    2.0 * d - 1.0, np.ones_like(d)], axis=0)
    w = _inverse_pv(tuple(view), tuple(projection)) @ ndc
    return (w[:3] / w[3]).T


def world_to_pixels(points, view, projection, width: int, height: int):
    """Project world points (N, 3) → (rows, cols, depth-buffer values), floats."""
    p = np.atleast_2d(np.asarray(points, dtype=np.float64))
    h = np.c_[p, np.ones(len(p))].T
    clip = gl_matrix(projection) @ gl_matrix(view) @ h
    ndc = clip[:3] / clip[3]
    cols = (ndc[0] + 1.0) * width / 2.0
    rows = (1.0 - ndc[1]) * height / 2.0 - 1.0
    return rows, cols, (ndc[2] + 1.0) / 2.0


def camera_eye(view) -> np.ndarray:
    """The camera centre in the world, read from the view matrix itself."""
    return np.linalg.inv(gl_matrix(view))[:3, 3].copy()


def focal_px(projection, height: int) -> float:
    """Focal length in pixels along the image's vertical axis."""
    return float(gl_matrix(projection)[1, 1] * height / 2.0)


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Least-squares sphere through surface points (algebraic fit: |p|² = 2c·p + k).

    Returns (centre, radius), or None when the points are too few or degenerate. Points are
    taken relative to their mean so the normal equations stay well conditioned."""
    if len(points) < 8:
        return None
    mu = points.mean(axis=0)
    q = points - mu
    a = np.c_[2.0 * q, np.ones(len(q))]
    b = (q * q).sum(axis=1)
    sol, _, rank, _ = np.linalg.lstsq(a, b, rcond=None)
    if rank < 4:
        return None
    c = sol[:3]
    r2 = float(sol[3] + c @ c)
    if r2 <= 0.0:
        return None
    return c + mu, float(np.sqrt(r2))


def _robust_sphere(points: np.ndarray, radius_range: tuple[float, float], tol: float
                   ) -> tuple[np.ndarray, float, np.ndarray] | None:
    """Sphere fit that drops points more than `tol` off the sphere and refits (a stray stem
    pixel, a neighbour's edge). Returns (centre, radius, inlier mask) or None."""
    lo, hi = radius_range
    keep = np.ones(len(points), dtype=bool)
    for _ in range(4):
        fit = fit_sphere(points[keep])
        if fit is None:
            return None
        c, r = fit
        if not lo <= r <= hi:
            return None
        new = np.abs(np.linalg.norm(points - c, axis=1) - r) < tol
        if new.sum() < 8:
            return None
        if (new == keep).all():
            break
        keep = new
    return c, r, keep


def _split_two(points: np.ndarray) -> np.ndarray:
    """Two-means on 3-D points, seeded at the ends of their principal axis: a boolean label."""
    q = points - points.mean(axis=0)
    axis = np.linalg.svd(q, full_matrices=False)[2][0]
    t = q @ axis
    a, b = points[np.argmin(t)], points[np.argmax(t)]
    lab = np.zeros(len(points), dtype=bool)
    for _ in range(8):
        lab = np.linalg.norm(points - b, axis=1) < np.linalg.norm(points - a, axis=1)
        if lab.all() or not lab.any():
            break
        a, b = points[~lab].mean(axis=0), points[lab].mean(axis=0)
    return lab


def spheres_from_surface(points: np.ndarray, radius_range: tuple[float, float],
                         min_points: int = 10, tol: float = 0.0015, depth: int = 2
                         ) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """Fruit spheres in one blob of visible surface (two fruit of one colour can touch in the
    image). A blob whose points a single sphere explains (≥ 85 % within `tol`) is one fruit;
    its leftovers, if enough, are tried as another. A blob no sphere explains is split in two
    (2-means) and each half tried again, `depth` times at most. Returns (centre, radius,
    member mask over `points`) per sphere found; empty if none fits."""
    idx = np.arange(len(points))
    fit = _robust_sphere(points, radius_range, tol)
    if fit is not None and fit[2].mean() >= 0.85:
        c, r, inl = fit
        out = [(c, r, inl)]
        rest = idx[~inl]
        if len(rest) >= min_points and depth > 0:
            for c2, r2, m2 in spheres_from_surface(points[rest], radius_range, min_points, tol,
                                                    depth - 1):
                full = np.zeros(len(points), dtype=bool)
                full[rest[m2]] = True
                out.append((c2, r2, full))
        return out
    if depth == 0 or len(points) < 2 * min_points:
        return [] if fit is None else [fit]
    lab = _split_two(points)
    out = []
    for side in (lab, ~lab):
        sub = idx[side]
        if len(sub) < min_points:
            continue
        for c2, r2, m2 in spheres_from_surface(points[sub], radius_range, min_points, tol,
                                                depth - 1):
            full = np.zeros(len(points), dtype=bool)
            full[sub[m2]] = True
            out.append((c2, r2, full))
    return out


def pushed_back_centre(points: np.ndarray, eye: np.ndarray, radius: float) -> np.ndarray:
    """The paper's rule: the visible point nearest the camera pushed back along its viewing
    ray by the fruit radius (exact for an unoccluded sphere; the fallback here)."""
    dist = np.linalg.norm(points - eye, axis=1)
    near = points[np.argsort(dist)[: max(1, len(points) // 20)]].mean(axis=0)
    ray = (near - eye) / max(float(np.linalg.norm(near - eye)), 1e-9)
    return near + radius * ray
