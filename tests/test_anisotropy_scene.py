"""Anisotropy in scenes: the ladder's anisotropy rows, scene-file keys and their errors, the
objects' tangents (sphere rule, planes, meshes with and without uvs), the generated kernels (an
isotropic scene compiles no anisotropic code; an anisotropic kernel renders an isotropic scene
bit-identically) and a render whose highlight spreads along the tangent."""

from pathlib import Path

import numpy as np
import pytest
from test_cli import TINY_ARGS, fake_render, files_in, run  # noqa: F401 (fake_render: a fixture)

from wpt import scene as S
from wpt.errors import WptError
from wpt.scene.camera import camera_basis

# --- the ladder --------------------------------------------------------------------------------


def test_ladder_rows_are_every_material_row_times_every_anisotropy():
    lad = S.default_ladder("ggx", (0.2, 0.6), rows=("metal", "plastic"), anisotropy=(0.0, 0.5, 0.9))
    assert lad.ladder.rows == ("metal",) * 3 + ("plastic",) * 3
    assert lad.ladder.anisotropy == (0.0, 0.5, 0.9) * 2
    spheres = lad.materials[:-1]
    assert [m.anisotropy for m in spheres] == [a for a in (0.0, 0.5, 0.9) for _r in (0.2, 0.6)] * 2
    assert [m.kind for m in spheres] == ["conductor"] * 6 + ["plastic"] * 6
    assert [m.anisotropic for m in spheres[:6]] == [False, False, True, True, True, True]
    assert lad.camera.height == 6 * S.ROW_HEIGHT_PX
    assert S.default_ladder("ggx", (0.5,)).ladder.anisotropy == ()


def test_ladder_spheres_have_the_sphere_rule_about_y():
    lad = S.default_ladder("ggx", (0.5,), anisotropy=(0.9,))
    sphere = lad.objects[0]
    c = np.asarray(S.sphere_centers(1)[0])
    want = np.cross([0.0, 1.0, 0.0], np.asarray(sphere.vertices, float) - c)
    np.testing.assert_allclose(sphere.tangents, want, atol=1e-6)
    assert sphere.tangent_rule == "radial" and lad.objects[-1].tangent_rule == "plane"


def test_render_writes_the_anisotropy_in_names_and_metadata(tmp_path, capsys, fake_render):  # noqa: F811
    from wpt.io import images as image_io

    rc, out, _ = run(["render", "--anisotropy", "0:0.9:4", *TINY_ARGS, "--out", str(tmp_path)], capsys)
    assert rc == 0 and len(fake_render) == 1
    assert fake_render[0]["scene"].ladder.anisotropy == (0.0, 0.3, 0.6, 0.9)
    exr = next(tmp_path.glob("*.exr"))
    assert "_a0.0-0.9x4_" in exr.name, files_in(tmp_path)
    _, meta = image_io.read_exr(exr)
    assert meta["wpt:anisotropy"] == "0.0,0.3,0.6,0.9" and meta["wpt:rows"] == "metal,metal,metal,metal"


def test_isotropic_render_keeps_its_names_and_metadata(tmp_path, capsys, fake_render):  # noqa: F811
    from wpt.io import images as image_io

    rc, out, _ = run(["render", *TINY_ARGS, "--out", str(tmp_path)], capsys)
    assert rc == 0
    exr = next(tmp_path.glob("*.exr"))
    assert exr.name == "ladder_ggx_r0.1-0.9x3_gold_vndf_hc_4spp_s0_96x64.exr"
    assert "wpt:anisotropy" not in image_io.read_exr(exr)[1]


@pytest.mark.parametrize("argv, words", [
    (["--anisotropy", "0.5", "--ndf", "phong"], ("anisotropy", "'phong'", "beckmann, trowbridge_reitz, ggx")),
    (["--anisotropy", "0:1.5"], ("anisotropy 1.5 is outside [0, 1]",)),
    (["--anisotropy", "x"], ("anisotropy 'x'", "not a number")),
    (["--anisotropy", "0.9", "--multiscatter", "random-walk"], ("random-walk", "isotropic only")),
    (["--anisotropy", "0:1:300"], ("number of anisotropy values",)),
])
def test_render_rejects_bad_anisotropy(tmp_path, capsys, fake_render, argv, words):  # noqa: F811
    rc, out, err = run(["render", *argv, *TINY_ARGS, "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and not fake_render and not (tmp_path / "o").exists()
    line = err.strip().splitlines()[0]
    assert all(w in line for w in words), err


# --- scene files -------------------------------------------------------------------------------


def _scene(tmp_path, material: str, objects: str = "") -> Path:
    p = tmp_path / "s.toml"
    p.write_text(f"""
[camera]
origin = [0, 0, 5]
target = [0, 0, 0]
width = 16
height = 16
[materials.m]
{material}
[[objects]]
type = "sphere"
material = "m"
{objects}
""")
    return p


def test_scene_files_take_anisotropy_or_two_alphas(tmp_path):
    m = S.load_scene(_scene(tmp_path, 'roughness = 0.5\nanisotropy = 0.9')).materials[0]
    aspect = np.sqrt(1 - 0.9 * 0.9)
    assert m.alphas() == pytest.approx((0.25 / aspect, 0.25 * aspect)) and m.anisotropic
    m = S.load_scene(_scene(tmp_path, 'alpha_x = 0.4\nalpha_y = 0.1\nndf = "beckmann"')).materials[0]
    assert m.alphas() == (0.4, 0.1) and m.alpha == pytest.approx(0.2) and m.roughness == pytest.approx(0.2**0.5)
    lad = tmp_path / "l.toml"
    lad.write_text('[ladder]\nroughness = "0.2:0.8:3"\nanisotropy = [0.0, 0.9]\n')
    assert S.load_scene(lad).ladder.anisotropy == (0.0, 0.9)
    lad.write_text('[ladder]\nanisotropy = "0:0.9:4"\n')
    assert S.load_scene(lad).ladder.anisotropy == (0.0, 0.3, 0.6, 0.9)
    assert S.load_scene(lad, anisotropy=(0.5,)).ladder.anisotropy == (0.5,)


@pytest.mark.parametrize("material, words", [
    ('alpha_x = 0.4', ("needs both 'alpha_x' and 'alpha_y'",)),
    ('alpha_x = 0.4\nalpha_y = 0.1\nanisotropy = 0.5', ("gives both 'alpha_x'/'alpha_y' and 'anisotropy'",)),
    ('alpha_x = 0.4\nalpha_y = 0.1\nroughness = 0.5', ("gives both 'alpha_x'/'alpha_y' and 'roughness'",)),
    ('anisotropy = 1.2', ("materials.m.anisotropy", "outside [0, 1]")),
    ('alpha_x = 4.0\nalpha_y = 0.1', ("materials.m.alpha_x", "outside [0, 3.1623]")),
    ('ndf = "phong"\nanisotropy = 0.5', ("materials.m.anisotropy", "'phong'", "ggx")),
    ('anisotropy = 0.5\nmultiscatter = "random-walk"', ("materials.m.multiscatter", "isotropic only")),
    ('kind = "diffuse"\nanisotropy = 0.5', ("'materials.m.anisotropy' does not apply to kind 'diffuse'",)),
])
def test_scene_file_anisotropy_errors(tmp_path, material, words):
    with pytest.raises(WptError) as e:
        S.load_scene(_scene(tmp_path, material))
    assert all(w in str(e.value) for w in words), str(e.value)


def test_scene_file_anisotropy_on_a_general_scene_is_ladder_only(tmp_path):
    with pytest.raises(WptError, match="anisotropy applies only to ladder scenes"):
        S.load_scene(_scene(tmp_path, "roughness = 0.5"), anisotropy=(0.5,))


def test_sphere_tangent_axis_and_plane_u_axis(tmp_path):
    s = S.load_scene(_scene(tmp_path, "anisotropy = 0.5", 'center = [1, 2, 3]\ntangent_axis = [0, 0, 2]'))
    sphere = s.objects[0]
    want = np.cross([0.0, 0.0, 1.0], np.asarray(sphere.vertices, float) - [1, 2, 3])
    np.testing.assert_allclose(sphere.tangents, want, atol=1e-5)
    with pytest.raises(WptError, match="tangent_axis' has zero length"):
        S.load_scene(_scene(tmp_path, "anisotropy = 0.5", "tangent_axis = [0, 0, 0]"))
    p = tmp_path / "p.toml"
    p.write_text(_scene(tmp_path, "anisotropy = 0.5").read_text().replace(
        'type = "sphere"', 'type = "plane"\nsize = [2, 3]\nnormal = [0, 0, 1]'))
    plane = S.load_scene(p).objects[0]
    u, _v, _n = S.quad_frame((0, 0, 1))
    np.testing.assert_allclose(plane.tangents, np.tile(u, (4, 1)), atol=1e-7)
    assert plane.tangent_rule == "plane"


def _obj(path: Path, with_uv: bool):
    """A unit square in the xy-plane as an OBJ file, its uvs (if any) rotated by 90 degrees so
    that growing u runs along +y."""
    lines = ["v 0 0 0", "v 1 0 0", "v 1 1 0", "v 0 1 0"]
    if with_uv:
        lines += ["vt 0 0", "vt 0 1", "vt 1 1", "vt 1 0", "f 1/1 2/2 3/3", "f 1/1 3/3 4/4"]
    else:
        lines += ["f 1 2 3", "f 1 3 4"]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("with_uv, rule", [(True, "uv"), (False, "radial")])
def test_mesh_tangents_from_uvs_else_the_sphere_rule(tmp_path, capsys, with_uv, rule):
    _obj(tmp_path / "sq.obj", with_uv)
    p = tmp_path / "m.toml"
    p.write_text(_scene(tmp_path, "anisotropy = 0.5").read_text().replace(
        'type = "sphere"', 'type = "mesh"\nfile = "sq.obj"\ntangent_axis = [0, 0, 1]'))
    obj = S.load_scene(p).objects[0]
    assert obj.tangent_rule == rule
    t = np.asarray(obj.tangents, float)
    if with_uv:  # growing u runs along +y
        np.testing.assert_allclose(t / np.linalg.norm(t, axis=1, keepdims=True), np.tile([0, 1, 0], (len(t), 1)),
                                   atol=1e-6)
    else:  # axis z about the box centre (0.5, 0.5, 0)
        np.testing.assert_allclose(t, np.cross([0, 0, 1], np.asarray(obj.vertices, float) - [0.5, 0.5, 0]), atol=1e-6)
    from wpt.cli.render import tangent_note

    assert tangent_note(S.load_scene(p)) == f"wpt: tangents: mesh_0 {rule}"


def test_uv_tangents_of_a_uv_sphere_follow_its_azimuth():
    # MikkTSpace-like tangents of a uv-mapped sphere (u = azimuth / 2 pi about z) equal the
    # sphere rule z x (p - c), normalized, away from the poles and the seam (within 2 degrees).
    n_u, n_v = 64, 32
    phi = np.linspace(0, 2 * np.pi, n_u + 1)
    theta = np.linspace(0.1, np.pi - 0.1, n_v)
    P, T = np.meshgrid(phi, theta, indexing="ij")
    v = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    uv = np.stack([P / (2 * np.pi), T / np.pi], -1).reshape(-1, 2)
    idx = np.arange((n_u + 1) * n_v).reshape(n_u + 1, n_v)
    q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    f = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    t = S.uv_tangents(v, f, uv, v)
    want = np.cross([0, 0, 1.0], v)
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    inner = ((P > 0) & (P < 2 * np.pi)).reshape(-1)  # the seam's copies touch one side only
    angle = np.degrees(np.arccos(np.clip(np.sum(t * want, axis=1), -1, 1)))
    assert angle[inner].max() < 2.0 and angle[~inner].max() < 3.0


def test_shapes_share_a_bottom_level_only_with_the_same_tangents():
    from wpt.accel.build import build

    v, f, _n = S.icosphere((0, 0, 0), 1.0, 1)
    w = v + np.float32(3.0)
    ta, tb = S.radial_tangents(v, (0, 0, 0), (0, 1, 0)), S.radial_tangents(w, (3, 3, 3), (0, 1, 0))
    tc = S.radial_tangents(w, (3, 3, 3), (1, 0, 0))
    assert build([(v, f), (w, f)]).n_blas == 1
    assert build([(v, f, ta), (w, f, tb)]).n_blas == 1  # the same tangents: shared
    assert build([(v, f, ta), (w, f, tc)]).n_blas == 2  # other tangents: a bottom level each


# --- kernels -----------------------------------------------------------------------------------

ANISO_MARKERS = ("tangent_frame(surf, face, u, v, ns)", "facet_alpha(wm, ax, ay)")


def test_an_isotropic_scene_compiles_no_anisotropic_code():
    from wpt.render.kernel import generated_source
    from wpt.render.renderer import get_kernel, scene_config

    iso = scene_config(S.default_ladder("ggx", (0.1, 0.5), spp=1, anisotropy=(0.0,)))
    aniso = scene_config(S.default_ladder("ggx", (0.1, 0.5), spp=1, anisotropy=(0.0, 0.9)))
    assert iso[5] is False and aniso[5] is True
    iso_src, aniso_src = generated_source(get_kernel(iso)), generated_source(get_kernel(aniso))
    for marker in ANISO_MARKERS:
        assert marker not in iso_src and marker in aniso_src, marker


def test_an_anisotropic_kernel_renders_an_isotropic_scene_bit_identically(monkeypatch):
    # the anisotropic kernel runs an isotropic material's own code and frame: same pixels
    from wpt.render import renderer as R

    scene = S.with_resolution(S.default_ladder("ggx", (0.3, 0.7), spp=4), 48, 48)  # the highlight test's kernels
    iso = R.render(scene, threads=1).image
    config = R.scene_config(scene)
    monkeypatch.setattr(R, "scene_config", lambda s: (*config[:5], True))
    assert np.array_equal(R.render(scene, threads=1).image, iso)


def _highlight_elongation(a: float) -> float:
    """Horizontal over vertical second moment of one sphere's highlight (pixels above half its
    peak luminance, weighted by the excess) on a one-rung ladder at roughness 0.5, anisotropy a."""
    from wpt.render.renderer import render

    sc = S.with_resolution(S.default_ladder("ggx", (0.5,), anisotropy=(a,), spp=16), 128, 128)
    lum = render(sc, threads=2).image @ np.array([0.2126, 0.7152, 0.0722])
    o, f, r, u, th = camera_basis(sc.camera)
    ys, xs = np.mgrid[0:128, 0:128]
    d = f + ((2 * (xs + 0.5) / 128 - 1) * th)[..., None] * r + ((1 - 2 * (ys + 0.5) / 128) * th)[..., None] * u
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    oc = np.asarray(o) - np.array(S.sphere_centers(1)[0])
    disk = (d @ oc) ** 2 - (oc @ oc - 1.0) > 0  # camera rays that hit the sphere
    w = np.where(disk, np.maximum(lum - 0.5 * lum[disk].max(), 0.0), 0.0)
    cx, cy = (w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()
    return float((w * (xs - cx) ** 2).sum() / (w * (ys - cy) ** 2).sum())


def test_highlight_spreads_along_the_tangent():
    # On the ladder's sphere (tangent = growing azimuth about +y: horizontal in the image where the
    # highlight sits), a = 0.9 gives alpha_x / alpha_y = 10: the highlight's horizontal second
    # moment over its vertical one is ~5 (measured 5.1 at 32 spp), against ~1.1 for a = 0 (the
    # sphere's curvature); asserted with a wide margin for the 16-spp noise.
    iso, aniso = _highlight_elongation(0.0), _highlight_elongation(0.9)
    assert iso < 1.6 and aniso > 3.0 and aniso > 2.5 * iso, (iso, aniso)
