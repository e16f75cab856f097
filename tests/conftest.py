"""Shared fixtures: a tiny default ladder and helpers for locating its spheres in the image."""

from __future__ import annotations

import math

import numpy as np
import pytest

TINY_ROUGHNESS = (0.1, 0.5, 0.9)
TINY_SIZE = (96, 64)  # the 3-rung ladder's 384 x 256 at a quarter of the size
TINY_SPP = 4


def build_tiny_ladder(spp: int = TINY_SPP, seed: int = 0, size=TINY_SIZE, roughness=TINY_ROUGHNESS, **kw):
    from wpt import scene

    s = scene.default_ladder("ggx", roughness, spp=spp, seed=seed, **kw)
    return scene.with_resolution(s, *size)


@pytest.fixture(scope="session")
def tiny_ladder():
    """The default 3-rung ladder (r = 0.1, 0.5, 0.9) at 96 x 64 pixels and 4 spp."""
    return build_tiny_ladder()


def project(camera, point) -> tuple[float, float]:
    """Pixel (column, row) of a world point for the pinhole camera (row 0 at the top, horizontal
    field of view ``fov_deg``), the convention the renderer uses."""
    o = np.asarray(camera.origin, float)
    fwd = np.asarray(camera.target, float) - o
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(camera.up, float))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    d = np.asarray(point, float) - o
    x, y, z = d @ right, d @ up, d @ fwd
    tan_h = math.tan(math.radians(camera.fov_deg) / 2)
    px_per_unit = camera.width / 2 / tan_h
    col = camera.width / 2 + x / z * px_per_unit
    row = camera.height / 2 - y / z * px_per_unit
    return col, row


def projected_radius(camera, center, radius) -> float:
    """Approximate radius in pixels of a sphere seen by ``camera``."""
    o = np.asarray(camera.origin, float)
    dist = np.linalg.norm(np.asarray(center, float) - o)
    tan_h = math.tan(math.radians(camera.fov_deg) / 2)
    return radius / dist * camera.width / 2 / tan_h
