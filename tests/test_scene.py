"""Scene construction: the default ladder's geometry, scene files, and their error messages."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from wpt import scene as sc
from wpt.errors import WptError
from wpt.scene.spec import CONDUCTORS

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"


def tri_normals(vertices, faces):
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def assert_specs_equal(a, b):
    """Field-by-field equality of two SceneSpecs, arrays compared exactly (dtype and bits)."""
    assert type(a) is type(b)
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert np.array_equal(a, b)
    elif dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_specs_equal(getattr(a, f.name), getattr(b, f.name))
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_specs_equal(x, y)
    else:
        assert a == b


# ------------------------------------------------------------------------------------------
# Roughness parsing (pure)
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("0.1:0.9", (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)),
        ("0:1", (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)),
        ("0.1:0.9:3", (0.1, 0.5, 0.9)),
        ("0:1:5", (0.0, 0.25, 0.5, 0.75, 1.0)),
        ("0.3:0.3", (0.3,)),
        ("0.4:0.4:1", (0.4,)),
        ("0.2,0.05,1", (0.2, 0.05, 1.0)),
        ("0.5", (0.5,)),
    ],
)
def test_parse_roughness(text, expected):
    assert sc.parse_roughness(text) == expected


@pytest.mark.parametrize(
    "text", ["0.9:0.1", "a:b", "0.1:0.9:0", "0.1:0.9:-2", "0.1:0.9:x", "0.1:0.9:1", "1:2", "-0.1:0.5",
             "0.1,,0.2", "", "nan", "inf", "0.1:0.95", "1:2:3:4", "1.5"],
)
def test_parse_roughness_rejects(text):
    with pytest.raises(WptError):
        sc.parse_roughness(text)


def test_default_roughness_is_exact_decimals():
    assert sc.parse_roughness("0.1:0.9") == sc.DEFAULT_ROUGHNESS
    assert sc.DEFAULT_ROUGHNESS == tuple(float(f"0.{i}") for i in range(1, 10))


# ------------------------------------------------------------------------------------------
# The default ladder
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ladder9():
    return sc.default_ladder()


def test_ladder_camera_and_size(ladder9):
    cam = ladder9.camera
    assert cam.origin == (0.0, 2.5, 16.0)
    assert cam.target == (0.0, 1.0, 0.0)
    assert cam.up == (0.0, 1.0, 0.0)
    assert cam.fov_deg == 72.0
    assert (cam.width, cam.height) == (128 * 9, 256)
    assert sc.ladder_camera_distance(9) == 16.0
    assert sc.ladder_camera_distance(1) == pytest.approx(16 / 11)


def test_ladder_spheres(ladder9):
    spheres = ladder9.objects[:9]
    for i, obj in enumerate(spheres):
        expected = np.array([(i - 4) * 2.5, 1.0, 0.0])
        v = obj.vertices.astype(np.float64)
        assert obj.vertices.dtype == np.float32 and obj.faces.dtype == np.int32
        assert v.shape == (10242, 3) and obj.faces.shape == (20480, 3)  # icosphere subdivisions=5
        np.testing.assert_allclose(np.linalg.norm(v - expected, axis=1), 1.0, atol=1e-5)
        # smooth analytic normals: (v - c) / |v - c|
        np.testing.assert_allclose(obj.normals, v - expected, atol=1e-5)
        # outward winding
        centroid = v[obj.faces].mean(axis=1) - expected
        assert np.all(np.sum(tri_normals(v, obj.faces) * centroid, axis=1) > 0)
        m = ladder9.materials[obj.material]
        r = sc.DEFAULT_ROUGHNESS[i]
        assert (m.kind, m.ndf, m.roughness, m.alpha) == ("conductor", "ggx", r, r**2)
        assert (m.eta, m.k) == CONDUCTORS["gold"]
        assert m.fresnel == "conductor" and m.masking == "height-correlated"
        assert m.sampler == "vndf"
    # left to right in the image: increasing x
    xs = [o.vertices[:, 0].mean() for o in spheres]
    assert xs == sorted(xs)


def test_ladder_ground_light_env(ladder9):
    ground = ladder9.objects[-1]
    assert ground.faces.shape == (2, 3)
    v = ground.vertices
    assert np.all(v[:, 1] == 0.0)
    assert v[:, 0].min() == -50 and v[:, 0].max() == 50 and v[:, 2].min() == -50 and v[:, 2].max() == 50
    np.testing.assert_allclose(tri_normals(v, ground.faces), [[0, 1, 0]] * 2, atol=1e-12)
    gm = ladder9.materials[ground.material]
    assert gm.kind == "diffuse" and gm.base == (0.5, 0.5, 0.5)

    assert ladder9.env_radiance == (0.2, 0.2, 0.2)
    (light,) = ladder9.area_lights
    assert light.radiance == (10.0, 10.0, 10.0)
    lv = light.vertices.astype(np.float64)
    np.testing.assert_allclose(lv.mean(axis=0), [0, 10, 4])
    assert np.ptp(lv[:, 0]) == 6 and np.ptp(lv[:, 2]) == 6 and np.ptp(lv[:, 1]) == 0
    np.testing.assert_allclose(tri_normals(lv, light.faces), [[0, -1, 0]] * 2, atol=1e-12)


def test_ladder_spec_fields(ladder9):
    assert ladder9.spp == 64 and ladder9.seed == 0
    assert ladder9.max_depth == 8 and ladder9.rr_depth == 5
    assert ladder9.ladder.ndf == "ggx"
    assert ladder9.ladder.roughness == sc.DEFAULT_ROUGHNESS
    assert ladder9.ladder.alpha == tuple(r**2 for r in sc.DEFAULT_ROUGHNESS)
    assert ladder9.ladder.rows == ("metal",)
    assert ladder9.name == "ladder"


def test_ladder_n3_camera():
    s = sc.default_ladder(roughness=(0.1, 0.5, 0.9))
    assert s.camera.origin[2] == pytest.approx(16 * 3.5 / 11)
    assert (s.camera.width, s.camera.height) == (384, 256)
    centers = [o.vertices.astype(np.float64).mean(axis=0) for o in s.objects[:3]]
    np.testing.assert_allclose(centers, [[-2.5, 1, 0], [0, 1, 0], [2.5, 1, 0]], atol=1e-5)


def test_ladder_two_rows():
    s = sc.default_ladder(roughness=(0.2, 0.8), rows=("metal", "plastic"), material="silver")
    assert (s.camera.width, s.camera.height) == (256, 512)
    assert s.camera.target == (0.0, 2.25, 0.0) and s.camera.origin[1] == 3.75
    centers = [o.vertices.astype(np.float64).mean(axis=0) for o in s.objects[:4]]
    np.testing.assert_allclose(centers, [[-1.25, 1, 0], [1.25, 1, 0], [-1.25, 3.5, 0], [1.25, 3.5, 0]], atol=1e-5)
    kinds = [s.materials[o.material].kind for o in s.objects[:4]]
    assert kinds == ["conductor", "conductor", "plastic", "plastic"]
    assert (s.materials[0].eta, s.materials[0].k) == CONDUCTORS["silver"]
    p = s.materials[2]
    assert p.base == (0.8, 0.8, 0.8) and p.coat_ior == 1.5 and p.alpha == 0.2**2
    assert sc.ladder_row_materials(s) == ("silver", "plastic")
    assert s.ladder.rows == ("metal", "plastic")


def test_ladder_plastic_material():
    s = sc.default_ladder(roughness=(0.5,), material="plastic")
    assert s.materials[0].kind == "plastic"
    s2 = sc.default_ladder(roughness=(0.5,), material="plastic", rows=("metal", "plastic"))
    assert sc.ladder_row_materials(s2) == ("gold", "plastic")


def test_ladder_sampler_default_and_choice():
    assert sc.default_ladder("phong", (0.5,)).materials[0].sampler == "dcos"
    assert sc.default_ladder("ggx", (0.5,), sampler="cosine").materials[0].sampler == "cosine"
    with pytest.raises(WptError, match="phong"):
        sc.default_ladder("phong", (0.5,), sampler="vndf")


@pytest.mark.parametrize(
    "kw, word",
    [
        (dict(ndf="foo"), "foo"),
        (dict(material="tin"), "tin"),
        (dict(rows=("wood",)), "wood"),
        (dict(masking="bogus"), "bogus"),
        (dict(spp=0), "spp"),
        (dict(seed=-1), "seed"),
        (dict(roughness=(1.2,)), "1.2"),
    ],
)
def test_ladder_rejects(kw, word):
    with pytest.raises(WptError, match=word):
        sc.default_ladder(**kw)


def test_with_resolution(tiny_ladder):
    assert (tiny_ladder.camera.width, tiny_ladder.camera.height) == (96, 64)
    assert tiny_ladder.camera.fov_deg == 72.0
    with pytest.raises(WptError):
        sc.with_resolution(tiny_ladder, 0, 10)


def test_spec_digest_sensitive(ladder9):
    d = sc.spec_digest(ladder9)
    assert d == sc.spec_digest(sc.default_ladder())
    assert d != sc.spec_digest(sc.with_render_settings(ladder9, seed=1))
    assert d != sc.spec_digest(sc.default_ladder(material="copper"))


# ------------------------------------------------------------------------------------------
# Shipped scene files
# ------------------------------------------------------------------------------------------


def test_ladder_toml_equals_default(ladder9):
    from_file = sc.load_scene(SCENES / "ladder.toml")
    assert_specs_equal(from_file, ladder9)
    assert sc.spec_digest(from_file) == sc.spec_digest(ladder9)


def test_ladder_toml_overrides():
    s = sc.load_scene(SCENES / "ladder.toml", ndf="phong", roughness=(0.3,), spp=8, seed=3)
    assert_specs_equal(s, sc.default_ladder("phong", (0.3,), spp=8, seed=3))


def test_furnace_toml():
    s = sc.load_scene(SCENES / "furnace.toml")
    assert s.env_radiance == (1.0, 1.0, 1.0)
    assert s.area_lights == ()
    assert len(s.objects) == 1 and len(s.materials) == 1
    m = s.materials[0]
    assert m.kind == "conductor" and m.fresnel == "one"
    assert s.ladder is None and s.name == "furnace"


# ------------------------------------------------------------------------------------------
# Scene files written by the tests
# ------------------------------------------------------------------------------------------

GENERAL = """
[camera]
origin = [0, 1, 5]
target = [0, 1, 0]
fov = 50
width = 32
height = 24

[render]
spp = 2
seed = 7

[environment]
radiance = [0.1, 0.2, 0.3]

[materials.metal]
kind = "conductor"
preset = "copper"
ndf = "beckmann"
alpha = 0.09

[materials.custom]
eta = [1.0, 1.1, 1.2]
k = 2.0
roughness = 0.4
sampler = "cosine"
masking = "separable"

[materials.floor]
kind = "diffuse"
base = 0.3

[materials.coat]
kind = "plastic"
ndf = "phong"
roughness = 0.6
base = [0.2, 0.4, 0.6]
coat_ior = 1.4

[[objects]]
type = "sphere"
center = [0, 1, 0]
radius = 0.5
subdivisions = 2
material = "metal"

[[objects]]
type = "plane"
center = [0, 0, 0]
size = [10, 20]
normal = [0, 1, 0]
material = "floor"

[[lights]]
type = "quad"
center = [0, 5, 0]
size = 2
normal = [0, -1, 0]
radiance = 5
"""


def write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_general_scene(tmp_path):
    s = sc.load_scene(write(tmp_path, GENERAL))
    assert s.name == "scene" and s.spp == 2 and s.seed == 7 and s.max_depth == 8 and s.rr_depth == 5
    assert s.camera.width == 32 and s.camera.height == 24 and s.camera.fov_deg == 50.0
    assert s.env_radiance == (0.1, 0.2, 0.3)
    metal, custom, floor, coat = s.materials
    assert (metal.eta, metal.k) == CONDUCTORS["copper"]
    assert metal.ndf == "beckmann" and metal.alpha == 0.09 and metal.roughness == pytest.approx(0.3)
    assert metal.sampler == "vndf"  # beckmann's default
    assert custom.eta == (1.0, 1.1, 1.2) and custom.k == (2.0, 2.0, 2.0) and custom.sampler == "cosine"
    assert custom.masking == "separable" and custom.alpha == pytest.approx(0.16)
    assert floor.kind == "diffuse" and floor.base == (0.3, 0.3, 0.3)
    assert coat.kind == "plastic" and coat.sampler == "dcos" and coat.coat_ior == 1.4
    sphere, plane = s.objects
    assert sphere.material == 0 and plane.material == 2
    assert sphere.vertices.shape == (162, 3)
    np.testing.assert_allclose(np.linalg.norm(sphere.vertices - [0, 1, 0], axis=1), 0.5, atol=1e-6)
    assert np.ptp(plane.vertices[:, 0]) == 10 and np.ptp(plane.vertices[:, 2]) == 20
    (light,) = s.area_lights
    assert light.radiance == (5.0, 5.0, 5.0)
    np.testing.assert_allclose(tri_normals(light.vertices, light.faces), [[0, -1, 0]] * 2, atol=1e-12)


def test_general_scene_overrides(tmp_path):
    s = sc.load_scene(write(tmp_path, GENERAL), ndf="ggx", masking="vcavity", spp=9)
    micro = [m for m in s.materials if m.kind != "diffuse"]
    assert all(m.ndf == "ggx" and m.sampler == "vndf" and m.masking == "vcavity" for m in micro)
    assert s.spp == 9 and s.seed == 7
    with pytest.raises(WptError, match="ladder"):
        sc.load_scene(write(tmp_path, GENERAL), roughness=(0.5,))


def test_tilted_plane_winding(tmp_path):
    text = GENERAL.replace("normal = [0, 1, 0]", "normal = [1, 1, 0.5]")
    s = sc.load_scene(write(tmp_path, text))
    n = np.array([1, 1, 0.5]) / np.linalg.norm([1, 1, 0.5])
    np.testing.assert_allclose(tri_normals(s.objects[1].vertices, s.objects[1].faces), [n, n], atol=1e-6)


def test_ladder_table_range_string(tmp_path):
    p = write(tmp_path, '[ladder]\nndf = "beckmann"\nroughness = "0.1:0.9:3"\nrows = ["plastic"]\n', "ladder.toml")
    assert_specs_equal(sc.load_scene(p), sc.default_ladder("beckmann", (0.1, 0.5, 0.9), rows=("plastic",)))


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("radius = 0.5", "radus = 0.5", "objects[0].radus"),
        ("roughness = 0.4", "roughnes = 0.4", "materials.custom.roughnes"),
        ("fov = 50", "fovv = 50", "camera.fovv"),
        ("seed = 7", "sed = 7", "render.sed"),
        ("[environment]", "[enviroment]", "enviroment"),
        ("radiance = 5", "radiance = 5\nnormall = 1", "lights[0].normall"),
    ],
)
def test_unknown_keys(tmp_path, old, new, key):
    assert old in GENERAL
    p = write(tmp_path, GENERAL.replace(old, new, 1), "x.toml")
    with pytest.raises(WptError) as e:
        sc.load_scene(p)
    msg = str(e.value)
    assert f"unknown key {key!r}" in msg and str(p) in msg and "allowed:" in msg


@pytest.mark.parametrize(
    "text, word",
    [
        (GENERAL.replace("alpha = 0.09", "alpha = 0.09\nroughness = 0.3"), "both"),
        (GENERAL.replace('preset = "copper"', 'preset = "tin"'), "tin"),
        (GENERAL.replace('ndf = "beckmann"', 'ndf = "nope"'), "nope"),
        (GENERAL.replace('sampler = "cosine"', 'sampler = "vndf"\nndf = "phong"'), "phong"),
        (GENERAL.replace('masking = "separable"', 'masking = "smith"'), "smith"),
        (GENERAL.replace('material = "metal"', 'material = "steel"'), "steel"),
        (GENERAL.replace('type = "sphere"', 'type = "cube"'), "cube"),
        (GENERAL.replace("radius = 0.5", "radius = -1"), "radius"),
        (GENERAL.replace("roughness = 0.4", "roughness = 1.4"), "1.4"),
        (GENERAL.replace("width = 32", "width = 0"), "width"),
        (GENERAL.replace("spp = 2", "spp = 0"), "spp"),
        (GENERAL.replace("spp = 2", "spp = 2.5"), "spp"),
        (GENERAL.replace("k = 2.0", ""), "eta"),
        (GENERAL.replace("base = 0.3", "base = 0.3\nndf = 'ggx'"), "diffuse"),
        (GENERAL + "\n[ladder]\nndf = 'ggx'\n", "ladder"),
        ("[camera]\norigin = [0, 0, 1]\n", "target"),
        ("[camera\n", "TOML"),
        ("", "camera"),
    ],
)
def test_bad_scene_values(tmp_path, text, word):
    p = write(tmp_path, text, "bad.toml")
    with pytest.raises(WptError, match=word) as e:
        sc.load_scene(p)
    assert str(p) in str(e.value)


def test_missing_scene_file(tmp_path):
    with pytest.raises(WptError, match="not found"):
        sc.load_scene(tmp_path / "none.toml")


# ------------------------------------------------------------------------------------------
# Mesh files
# ------------------------------------------------------------------------------------------

MESH_SCENE = """
[camera]
origin = [0, 0, 5]
target = [0, 0, 0]

[materials.m]
roughness = 0.5

[[objects]]
type = "mesh"
file = "{file}"
translate = [1, 2, 3]
scale = 2
material = "m"

[[lights]]
type = "mesh"
file = "{file}"
radiance = [1, 2, 3]
"""

TETRA_OBJ = """v 0 0 0
v 1 0 0
v 0 1 0
v 0 0 1
f 1 3 2
f 1 2 4
f 1 4 3
f 2 3 4
"""


def test_mesh_objects(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "tetra.obj").write_text(TETRA_OBJ)
    s = sc.load_scene(write(tmp_path, MESH_SCENE.format(file="meshes/tetra.obj")))
    obj = s.objects[0]
    expected = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 2 + [1, 2, 3]
    np.testing.assert_allclose(obj.vertices, expected)
    np.testing.assert_allclose(np.linalg.norm(obj.normals, axis=1), 1.0, atol=1e-6)
    # vertex 0 touches three axis-aligned faces of equal area: normal is -(1,1,1)/sqrt(3)
    np.testing.assert_allclose(obj.normals[0], -np.ones(3) / math.sqrt(3), atol=1e-6)
    # area-weighted: vertex 1 sees faces with normals -z, -y (area 1/2 each) and (1,1,1) (area sqrt(3)/2)
    n1 = np.array([1, 1, 1]) / 2 + np.array([0, -1, -1]) / 2
    np.testing.assert_allclose(obj.normals[1], n1 / np.linalg.norm(n1), atol=1e-6)
    (light,) = s.area_lights
    assert light.radiance == (1.0, 2.0, 3.0) and light.faces.shape == (4, 3)


@pytest.mark.parametrize(
    "content, word",
    [
        (None, "not found"),
        ("this is not a mesh\n", "tetra.obj"),
        ("v 0 0 0\nv 1 0 0\n", "empty"),
        (TETRA_OBJ.replace("v 1 0 0", "v nan 0 0"), "non-finite"),
    ],
)
def test_bad_mesh_files(tmp_path, content, word):
    if content is not None:
        (tmp_path / "tetra.obj").write_text(content)
    with pytest.raises(WptError, match=word) as e:
        sc.load_scene(write(tmp_path, MESH_SCENE.format(file="tetra.obj")))
    assert "tetra.obj" in str(e.value)


def test_unreadable_binary_mesh(tmp_path):
    (tmp_path / "tetra.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01")
    with pytest.raises(WptError, match="tetra.ply"):
        sc.load_scene(write(tmp_path, MESH_SCENE.format(file="tetra.ply")))
