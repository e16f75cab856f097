"""Camera rays and analytic sphere coverage in numpy (no Warp), for masks and references.

The pinhole convention is the renderer's (:mod:`wpt.render.renderer`): horizontal field of view
``fov_deg``, square pixels, row 0 at the top, pixel (col, row) spans [col, col+1] x [row, row+1]
and a sample at fractional position (x, y) in the image looks along
normalize(fwd + sx right + sy up), sx = (2x/W - 1) tan(fov/2), sy = (1 - 2y/H) tan(fov/2) H/W.
"""

from __future__ import annotations

import math

import numpy as np

from wpt.scene.spec import Camera


def camera_basis(camera: Camera):
    """(origin, forward, right, up, tan(fov_x/2)) as float64."""
    o = np.asarray(camera.origin, float)
    f = np.asarray(camera.target, float) - o
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(camera.up, float))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return o, f, r, u, math.tan(math.radians(camera.fov_deg) / 2)


def rays_through(camera: Camera, x, y):
    """Unit ray directions through image positions (x, y) (arrays of pixels, broadcast; row 0 at
    the top, (0, 0) the image's top-left corner), shape broadcast(x, y) + (3,), and the origin (3,)."""
    o, f, r, u, th = camera_basis(camera)
    w, h = camera.width, camera.height
    x, y = np.asarray(x, float), np.asarray(y, float)
    sx, sy = np.broadcast_arrays((2 * x / w - 1) * th, (1 - 2 * y / h) * th * h / w)
    d = f + sx[..., None] * r + sy[..., None] * u
    return d / np.linalg.norm(d, axis=-1, keepdims=True), o


def subpixel_rays(camera: Camera, rows, cols, offsets):
    """Unit ray directions (N, K, 3) through pixels (rows[i], cols[i]) at the fractional
    positions ``offsets`` (K, 2) = (dx, dy) inside the pixel, and the origin (3,)."""
    rows, cols, offsets = np.asarray(rows, float), np.asarray(cols, float), np.asarray(offsets, float)
    return rays_through(camera, cols[:, None] + offsets[None, :, 0], rows[:, None] + offsets[None, :, 1])


def camera_rays(camera: Camera, sub: int = 1):
    """Unit ray directions through a sub x sub grid of points inside every pixel, shape
    (H, W, sub*sub, 3) (sub = 1: pixel centres), and the origin (3,)."""
    offs = (np.arange(sub) + 0.5) / sub
    ox, oy = np.meshgrid(offs, offs, indexing="xy")
    x = np.arange(camera.width)[None, :, None] + ox.reshape(-1)[None, None, :]
    y = np.arange(camera.height)[:, None, None] + oy.reshape(-1)[None, None, :]
    return rays_through(camera, x, y)


def ray_sphere(o, d, center, radius):
    """Nearest positive hit distance of rays (o, d) with a sphere (inf where missed)."""
    oc = o - np.asarray(center, float)
    b = np.sum(d * oc, axis=-1)
    c = np.dot(oc, oc) - radius * radius
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)
    return np.where((disc > 0) & (t > 0), t, np.inf)


def sphere_mask(camera: Camera, center, radius: float, shrink: float = 0.1) -> np.ndarray:
    """(H, W) bool: pixel centres whose ray hits the concentric sphere of radius (1 - shrink) r,
    i.e. the sphere's projection shrunk by ``shrink`` (so no mask pixel touches the silhouette)."""
    d, o = camera_rays(camera, 1)
    return np.isfinite(ray_sphere(o, d[:, :, 0], center, radius * (1 - shrink)))
