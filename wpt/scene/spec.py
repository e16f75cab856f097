"""Plain data that describes a scene to the renderer (no Warp, no file formats).

:mod:`wpt.scene` builds these from TOML files or from the default-ladder generator;
:mod:`wpt.render.renderer` turns them into Warp arrays and kernels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wpt import names
from wpt.names import CONDUCTORS, FRESNEL_MODES  # noqa: F401 (re-exported: the scene's vocabulary)

Vec3 = tuple[float, float, float]

MATERIAL_KINDS = tuple(names.MATERIAL_KINDS)


@dataclass(frozen=True)
class Camera:
    """Pinhole camera; ``fov_deg`` is the full *horizontal* field of view."""

    origin: Vec3
    target: Vec3
    up: Vec3
    fov_deg: float
    width: int
    height: int


@dataclass(frozen=True)
class Material:
    """One surface material.

    ``kind`` is ``conductor`` (microfacet metal), ``plastic`` (Lambert base under a rough
    dielectric coat) or ``diffuse`` (Lambert). ``roughness`` is the perceptual roughness r and
    ``alpha`` the microfacet alpha actually used (alpha = r**2 unless given directly).
    ``fresnel`` is ``conductor`` (exact conductor Fresnel with ``eta``/``k``) or ``one`` (F = 1,
    for white-furnace scenes). ``base`` is the plastic base colour or the diffuse albedo;
    ``coat_ior`` the plastic coat's index of refraction (1.5 gives F0 = 0.04). ``multiscatter``
    is a conductor's multiple-scattering mode (:data:`wpt.names.MULTISCATTER`; the plastic's coat
    keeps its single-scattering lobe).
    """

    kind: str = "conductor"
    ndf: str = "ggx"
    roughness: float = 0.5
    alpha: float = 0.25
    sampler: str = "vndf"
    masking: str = "height-correlated"
    fresnel: str = "conductor"
    eta: Vec3 = CONDUCTORS["gold"][0]
    k: Vec3 = CONDUCTORS["gold"][1]
    base: Vec3 = (0.8, 0.8, 0.8)
    coat_ior: float = 1.5
    name: str = ""
    multiscatter: str = "none"


@dataclass(frozen=True)
class MeshObject:
    """A triangle mesh in world space with smooth per-vertex normals and one material index."""

    vertices: np.ndarray  # (V, 3) float
    faces: np.ndarray  # (F, 3) int
    normals: np.ndarray  # (V, 3) float, unit
    material: int
    name: str = ""


@dataclass(frozen=True)
class AreaLight:
    """A one-sided emitting triangle mesh: it emits ``radiance`` on the side its faces' winding
    (right-hand rule) points to."""

    vertices: np.ndarray
    faces: np.ndarray
    radiance: Vec3
    name: str = ""


@dataclass(frozen=True)
class Ladder:
    """What a roughness-ladder scene holds, for metadata and for per-rung analysis."""

    ndf: str
    roughness: tuple[float, ...]
    alpha: tuple[float, ...]
    rows: tuple[str, ...] = ("metal",)
    multiscatter: str = "none"  # the metal rows' mode


@dataclass(frozen=True)
class SceneSpec:
    """Everything the renderer needs."""

    name: str
    camera: Camera
    materials: tuple[Material, ...]
    objects: tuple[MeshObject, ...]
    env_radiance: Vec3 = (0.0, 0.0, 0.0)
    area_lights: tuple[AreaLight, ...] = ()
    spp: int = 64
    max_depth: int = 8  # path segments; max_depth - 1 bounces
    rr_depth: int = 5  # Russian roulette only after this many bounces
    seed: int = 0
    ladder: Ladder | None = None
    extra: dict = field(default_factory=dict)
