"""Plain data that describes a scene to the renderer (no Warp, no file formats).

:mod:`wpt.scene` builds these from TOML files or from the default-ladder generator;
:mod:`wpt.render.renderer` turns them into Warp arrays and kernels.
"""

from __future__ import annotations

import math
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
    keeps its single-scattering lobe). ``anisotropy`` a in [0, 1] splits ``alpha`` into
    alpha_x = alpha / aspect along the surface's tangent and alpha_y = alpha aspect along the
    bitangent, aspect = sqrt(1 - 0.9 a) (Burley 2012); ``alpha_xy`` gives the two directly (then
    ``alpha`` is their geometric mean). See :meth:`alphas`.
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
    anisotropy: float = 0.0
    alpha_xy: tuple[float, float] | None = None

    def alphas(self) -> tuple[float, float]:
        """(alpha_x, alpha_y): ``alpha_xy`` if given, else Burley's split of ``alpha`` by
        ``anisotropy`` ((alpha, alpha) at a = 0)."""
        if self.alpha_xy is not None:
            return (float(self.alpha_xy[0]), float(self.alpha_xy[1]))
        if self.anisotropy == 0.0:
            return (self.alpha, self.alpha)
        aspect = math.sqrt(1.0 - 0.9 * self.anisotropy)
        return (self.alpha / aspect, self.alpha * aspect)

    @property
    def anisotropic(self) -> bool:
        """Whether the material's two roughnesses differ on a rough lobe (a delta mirror has
        none to differ)."""
        ax, ay = self.alphas()
        return ax != ay and self.alpha >= names.DELTA_ALPHA and self.kind != "diffuse"


@dataclass(frozen=True)
class MeshObject:
    """A triangle mesh in world space with smooth per-vertex normals and one material index.

    ``tangents`` (V, 3) are the per-vertex tangents an anisotropic material's alpha_x runs along,
    interpolated across a triangle like the normals and made orthogonal to the shading normal at
    each hit (unnormalized: the sphere rule's axis x (v - c) interpolates to the exact tangent of
    the hit point); ``tangent_rule`` says where they came from (``radial``, ``plane``, ``uv``).
    None: the radial rule about the bounding box's centre and +y, when a render needs them."""

    vertices: np.ndarray  # (V, 3) float
    faces: np.ndarray  # (F, 3) int
    normals: np.ndarray  # (V, 3) float, unit
    material: int
    name: str = ""
    tangents: np.ndarray | None = None
    tangent_rule: str = ""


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
    #: the anisotropy of each image row, bottom first (one entry per entry of ``rows``, which then
    #: repeats a material row once per value); () for an isotropic ladder
    anisotropy: tuple[float, ...] = ()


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
