"""The default roughness ladder: spheres of growing roughness in rows, a ground, one area light and
the camera that frames them (see docs/reference.md, "The default ladder")."""

from __future__ import annotations

from collections.abc import Sequence

from wpt import limits, names
from wpt.errors import WptError
from wpt.scene.meshes import ICOSPHERE_SUBDIVISIONS, icosphere, plane_tangents, quad, radial_tangents
from wpt.scene.spec import (
    CONDUCTORS,
    AreaLight,
    Camera,
    Ladder,
    Material,
    MeshObject,
    SceneSpec,
)
from wpt.scene.validate import (
    DEFAULT_ROUGHNESS,
    check_anisotropy,
    check_ladder_material,
    check_masking,
    check_ndf,
    check_roughness,
    check_rows,
    check_seed,
    check_spp,
    resolve_sampler,
)

# Ladder layout constants (see docs/reference.md, "The default ladder").
SPHERE_SPACING = 2.5
ROW_SPACING = 2.5
RUNG_WIDTH_PX = 128
ROW_HEIGHT_PX = 256
LADDER_FOV_DEG = 72.0
PLASTIC_BASE = (0.8, 0.8, 0.8)
PLASTIC_COAT_IOR = 1.5
GROUND_SIZE = 100.0
GROUND_ALBEDO = (0.5, 0.5, 0.5)
LADDER_ENV = (0.2, 0.2, 0.2)
LADDER_LIGHT_CENTER = (0.0, 10.0, 4.0)
LADDER_LIGHT_SIZE = 6.0
LADDER_LIGHT_RADIANCE = (10.0, 10.0, 10.0)
#: The axis of the spheres' tangents (anisotropy's alpha_x runs along growing azimuth about it)
LADDER_TANGENT_AXIS = (0.0, 1.0, 0.0)


# --------------------------------------------------------------------------------------------
# The default ladder
# --------------------------------------------------------------------------------------------


def ladder_camera_distance(n: int) -> float:
    """Camera distance d = 16 (1.25 (N - 1) + 1) / 11 (16 for N = 9)."""
    return 16.0 * (1.25 * (n - 1) + 1.0) / 11.0


def ladder_camera(n_rungs: int, n_rows: int = 1, width: int | None = None, height: int | None = None) -> Camera:
    """The ladder's camera for ``n_rungs`` spheres per row and ``n_rows`` rows: from z =
    :func:`ladder_camera_distance`, 1.5 above the centre of the spheres (x = 0, y = 1 + lift, lift =
    half the rows' extent) and looking at it, at ``width`` x ``height`` pixels (default
    RUNG_WIDTH_PX per rung x ROW_HEIGHT_PX per row)."""
    lift = 0.5 * ROW_SPACING * (n_rows - 1)
    return Camera(
        origin=(0.0, 2.5 + lift, ladder_camera_distance(n_rungs)),
        target=(0.0, 1.0 + lift, 0.0),
        up=(0.0, 1.0, 0.0),
        fov_deg=LADDER_FOV_DEG,
        width=int(RUNG_WIDTH_PX * n_rungs if width is None else width),
        height=int(ROW_HEIGHT_PX * n_rows if height is None else height),
    )


def sphere_centers(n: int, rows: int = 1) -> list[tuple[float, float, float]]:
    """Centres of the ladder spheres, row-major: row j (0 = bottom) at y = 1 + 2.5 j, sphere i at
    x = (i - (N - 1) / 2) 2.5, z = 0."""
    return [
        ((i - (n - 1) / 2.0) * SPHERE_SPACING, 1.0 + ROW_SPACING * j, 0.0)
        for j in range(rows)
        for i in range(n)
    ]


def _row_material_name(row: str, material: str, rows: tuple[str, ...]) -> str:
    if row == "plastic":
        return "plastic"
    # The metal row uses --material if it is a metal; with a separate plastic row and
    # --material plastic it falls back to gold. A lone "metal" row with --material plastic
    # is plastic (the row simply shows --material).
    if material in CONDUCTORS:
        return material
    return "gold" if "plastic" in rows else material


def ladder_row_materials(scene: SceneSpec) -> tuple[str, ...]:
    """The material name of each ladder row ("gold", ..., "plastic"), bottom row first."""
    if scene.ladder is None:
        raise WptError(f"scene {scene.name!r} is not a ladder")
    n = len(scene.ladder.roughness)
    row_names = []
    for j in range(len(scene.ladder.rows)):
        m = scene.materials[j * n]
        if m.kind == "plastic":
            row_names.append("plastic")
        else:
            row_names.append(next((k for k, (eta, kk) in CONDUCTORS.items() if (eta, kk) == (m.eta, m.k)), "conductor"))
    return tuple(row_names)


def ladder_material(
    kind_name: str, ndf: str, roughness: float, sampler: str, masking: str, name: str = "",
    multiscatter: str = "none", anisotropy: float = 0.0,
) -> Material:
    """The material of one ladder sphere: a conductor preset (with ``multiscatter``) or the ladder
    plastic (whose coat keeps its single-scattering lobe), with ``anisotropy``."""
    alpha = roughness**2
    if kind_name == "plastic":
        return Material(
            kind="plastic", ndf=ndf, roughness=roughness, alpha=alpha, sampler=sampler,
            masking=masking, fresnel="conductor", base=PLASTIC_BASE, coat_ior=PLASTIC_COAT_IOR,
            name=name, anisotropy=anisotropy,
        )
    eta, k = CONDUCTORS[kind_name]
    return Material(
        kind="conductor", ndf=ndf, roughness=roughness, alpha=alpha, sampler=sampler,
        masking=masking, fresnel="conductor", eta=eta, k=k, name=name, multiscatter=multiscatter,
        anisotropy=anisotropy,
    )


def _image_rows(rows: tuple[str, ...], anisotropy) -> list[tuple[str, float | None]]:
    """(material row, anisotropy or None) of each image row, bottom first: every material row
    once per anisotropy value, in the order given."""
    if anisotropy is None:
        return [(r, None) for r in rows]
    return [(r, a) for r in rows for a in anisotropy]


def _check_anisotropy(anisotropy, ndf: str, multiscatter: str, n_rows: int):
    """The ladder's anisotropy values, checked against the NDF, the mode and the row cap."""
    if anisotropy is None:
        return None
    anisotropy = check_anisotropy(anisotropy)
    limits.check_cap("number of rows x anisotropy values", n_rows * len(anisotropy), limits.MAX_ROWS)
    if any(a != 0.0 for a in anisotropy):
        names.check_anisotropic(ndf)
        names.check_anisotropic_multiscatter(multiscatter)
    return anisotropy


def default_ladder(
    ndf: str = "ggx",
    roughness: Sequence[float] = DEFAULT_ROUGHNESS,
    *,
    material: str = "gold",
    rows: Sequence[str] = ("metal",),
    sampler: str | None = None,
    masking: str = "height-correlated",
    spp: int = 64,
    seed: int = 0,
    name: str = "ladder",
    multiscatter: str = "none",
    anisotropy: Sequence[float] | None = None,
) -> SceneSpec:
    """The roughness ladder: one row of spheres per entry of ``rows`` (and per ``anisotropy``
    value, every row once per value, bottom to top in the order given), one sphere per roughness
    value (alpha = r**2), on a grey ground under a constant sky and one square area light.
    ``sampler`` None picks the NDF's default sampler; ``multiscatter`` is the metal rows' mode;
    the spheres' tangents run along growing azimuth about +y. See docs/reference.md, "The default
    ladder"."""
    check_ndf(ndf)
    sampler = resolve_sampler(ndf, sampler)
    check_masking(masking)
    names.check_multiscatter(multiscatter, ndf, masking)
    check_ladder_material(material)
    rows = check_rows(rows)
    roughness = check_roughness(roughness)
    check_spp(spp)
    check_seed(seed)
    anisotropy = _check_anisotropy(anisotropy, ndf, multiscatter, len(rows))

    image_rows = _image_rows(rows, anisotropy)
    n, nrows = len(roughness), len(image_rows)
    limits.check_memory(f"a ladder of {n} x {nrows} spheres", n * nrows * limits.LADDER_SPHERE_BYTES)
    materials: list[Material] = []
    objects: list[MeshObject] = []
    centers = sphere_centers(n, nrows)
    for j, (row, a) in enumerate(image_rows):
        mat_name = _row_material_name(row, material, rows)
        for i, r in enumerate(roughness):
            label = f"{mat_name}_r{r!r}" + ("" if a is None else f"_a{a!r}")
            materials.append(ladder_material(mat_name, ndf, r, sampler, masking, name=label, multiscatter=multiscatter,
                                             anisotropy=a or 0.0))
            c = centers[j * n + i]
            v, f, nn = icosphere(c, 1.0, ICOSPHERE_SUBDIVISIONS)
            # tangents only where anisotropy may read them (an isotropic ladder neither stores nor hashes them)
            t = None if anisotropy is None else radial_tangents(v, c, LADDER_TANGENT_AXIS)
            objects.append(MeshObject(v, f, nn, material=len(materials) - 1, name=f"sphere_{j}_{i}", tangents=t,
                                      tangent_rule="radial"))
    materials.append(Material(kind="diffuse", base=GROUND_ALBEDO, name="ground"))
    gv, gf, gn = quad((0.0, 0.0, 0.0), (GROUND_SIZE, GROUND_SIZE), (0.0, 1.0, 0.0))
    objects.append(MeshObject(gv, gf, gn, material=len(materials) - 1, name="ground", tangent_rule="plane",
                              tangents=None if anisotropy is None else plane_tangents(gv, (0.0, 1.0, 0.0))))

    lv, lf, _ = quad(LADDER_LIGHT_CENTER, (LADDER_LIGHT_SIZE, LADDER_LIGHT_SIZE), (0.0, -1.0, 0.0))
    light = AreaLight(lv, lf, LADDER_LIGHT_RADIANCE, name="key")

    return SceneSpec(
        name=name,
        camera=ladder_camera(n, nrows),
        materials=tuple(materials),
        objects=tuple(objects),
        env_radiance=LADDER_ENV,
        area_lights=(light,),
        spp=spp,
        max_depth=8,
        rr_depth=5,
        seed=seed,
        ladder=Ladder(ndf=ndf, roughness=roughness, alpha=tuple(r**2 for r in roughness),
                      rows=tuple(r for r, _a in image_rows), multiscatter=multiscatter,
                      anisotropy=() if anisotropy is None else tuple(a for _r, a in image_rows)),
    )
