"""wpt compare: figures on synthetic images with known answers, analytic ladder masks, a real tiny
render compared with itself and with an offset copy, refusals (size, channels, masks, flags)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import project

from wpt.analysis import compare as cmp
from wpt.cli import main
from wpt.errors import WptError
from wpt.io import images as image_io

LAYOUT = cmp.LadderLayout((0.1, 0.5, 0.9))
W, H = 192, 128  # the 3-rung ladder at half its default size


@pytest.fixture(scope="module")
def regions():
    return cmp.ladder_regions(cmp.ladder_camera(3, 1, W, H), LAYOUT)


def masks_of(regions):
    return {r.name: r.mask for r in regions}


# --------------------------------------------------------------------------------------------
# Figures on synthetic images
# --------------------------------------------------------------------------------------------


def test_constant_offset_on_one_rung(regions):
    ref = np.full((H, W, 3), 0.5, np.float32)
    cand = ref.copy()
    m = masks_of(regions)
    cand[m["r=0.5"]] += np.float32(0.05)
    stats = cmp.rung_stats(cand, ref, m)
    s = stats["r=0.5"]
    assert s.mean_diff == pytest.approx(0.05, rel=1e-5)
    assert s.rel_diff == pytest.approx(0.1, rel=1e-5)
    assert s.rmse == pytest.approx(0.05, rel=1e-5)
    assert s.stderr == pytest.approx(0.0, abs=1e-7)  # a constant difference has no spread
    assert s.mean_diff_rgb == pytest.approx((0.05, 0.05, 0.05), rel=1e-5)
    assert s.rel_mse == pytest.approx(0.05**2 / (0.25 + cmp.REL_EPS), rel=1e-5)
    assert s.psnr == pytest.approx(10 * math.log10(1 / 0.05**2), rel=1e-5)
    for name in ("r=0.1", "r=0.9", "ground", "sky"):
        assert stats[name].mean_diff == 0.0 and stats[name].rmse == 0.0 and stats[name].psnr == math.inf
    whole = cmp.region_stats(cand, ref)
    assert whole.mean_diff == pytest.approx(0.05 * s.pixels / (W * H), rel=1e-5)
    bad = cmp.exceeding(list(stats.values()), 0.05)
    assert [b.name for b in bad] == ["r=0.5"]
    assert cmp.exceeding(list(stats.values()), 0.11) == []


def test_noise_of_known_variance():
    """i.i.d. Gaussian noise, sigma = 0.1 per channel, on a constant 0.5: RMSE = sigma, the
    per-pixel difference (channel mean) has sigma/sqrt(3), so s.e. = sigma/sqrt(3 n).
    Tolerances: 3% on RMSE and 5% on s.e. (their sampling errors are 0.2% and 0.3% here)."""
    rng = np.random.default_rng(1234)
    sigma, h, w = 0.1, 256, 256
    ref = np.full((h, w, 3), 0.5)
    cand = ref + rng.normal(0.0, sigma, ref.shape)
    s = cmp.region_stats(cand, ref)
    n = h * w
    assert s.rmse == pytest.approx(sigma, rel=0.03)
    assert s.stderr == pytest.approx(sigma / math.sqrt(3 * n), rel=0.05)
    assert abs(s.z) < 4.0  # no bias: the mean difference is within noise
    assert s.rel_stderr == pytest.approx(s.stderr / 0.5, rel=1e-9)
    assert s.psnr == pytest.approx(20.0, abs=0.3)
    assert s.rel_mse == pytest.approx(sigma**2 / (0.25 + cmp.REL_EPS), rel=0.03)
    # a per-pixel variance replaces the spread: exact sqrt(sum var)/n
    var = np.full((h, w), sigma**2 / 3)
    sv = cmp.region_stats(cand, ref, variance=var)
    assert sv.stderr == pytest.approx(sigma / math.sqrt(3 * n), rel=1e-12)
    # a bias of 5 standard errors is flagged by z
    sb = cmp.region_stats(cand + 5 * sigma / math.sqrt(3 * n), ref)
    assert 3.0 < sb.z < 7.0


def test_noise_per_rung(regions):
    rng = np.random.default_rng(7)
    sigma = 0.05
    ref = np.full((H, W, 3), 0.4)
    noise = rng.normal(0.0, sigma, (H, W, 1))  # the same in all channels: d_p has sigma
    stats = cmp.rung_stats(ref + noise, ref, masks_of(regions))
    for name, s in stats.items():
        assert s.pixels > 100, name
        # s.e. of a sample std with n >= 100 is under 7%; 25% keeps the test robust
        assert s.stderr == pytest.approx(sigma / math.sqrt(s.pixels), rel=0.25), name
        assert s.rmse == pytest.approx(sigma, rel=0.25), name


def test_zero_reference_and_json_nulls():
    ref = np.zeros((4, 4, 3))
    s = cmp.region_stats(ref + 0.1, ref)
    assert s.rel_diff == math.inf and cmp.exceeding([s], 1e9) == [s]
    d = s.to_dict()
    assert d["rel_diff"] is None and d["z"] is None  # JSON has no inf
    json.dumps(d, allow_nan=False)
    same = cmp.region_stats(ref, ref)
    assert same.rel_diff == 0.0 and same.psnr == math.inf


def test_check_images_refuses():
    a = np.zeros((4, 6, 3))
    with pytest.raises(WptError, match="sizes differ: c is 6x4, r is 6x5"):
        cmp.check_images(a, np.zeros((5, 6, 3)), ("c", "r"))
    b = a.copy()
    b[1, 2, 0] = np.nan
    with pytest.raises(WptError, match="1 pixel is NaN"):
        cmp.check_images(a, b)
    with pytest.raises(WptError, match="holds no pixel"):
        cmp.region_stats(a, a, np.zeros((4, 6), bool), name="empty")


# --------------------------------------------------------------------------------------------
# Masks
# --------------------------------------------------------------------------------------------


def test_ladder_camera_matches_default_ladder():
    from wpt import scene

    for n, rows in ((3, ("metal",)), (9, ("metal", "plastic"))):
        s = scene.default_ladder("ggx", tuple(0.1 * (i + 1) for i in range(n)), rows=rows)
        cam = s.camera
        assert cmp.ladder_camera(n, len(rows), cam.width, cam.height) == cam


def _pixel_rays(cam):
    """Unit rays through pixel centres, written out from the renderer's convention (README,
    wpt.render.renderer): sx = (2x/W - 1) tan(fov/2), sy = (1 - 2y/H) tan(fov/2) H/W, row 0 at the top."""
    o = np.asarray(cam.origin, float)
    f = np.asarray(cam.target, float) - o
    f /= np.linalg.norm(f)
    r = np.cross(f, cam.up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    t = math.tan(math.radians(cam.fov_deg) / 2)
    x = (np.arange(cam.width) + 0.5)[None, :, None]
    y = (np.arange(cam.height) + 0.5)[:, None, None]
    d = f + (2 * x / cam.width - 1) * t * r + (1 - 2 * y / cam.height) * t * cam.height / cam.width * u
    return d / np.linalg.norm(d, axis=-1, keepdims=True), o


def test_masks_sit_on_their_spheres(regions):
    from wpt import scene

    cam = cmp.ladder_camera(3, 1, W, H)
    rungs = [r for r in regions if r.kind == "rung"]
    assert [r.name for r in rungs] == ["r=0.1", "r=0.5", "r=0.9"]
    d, o = _pixel_rays(cam)
    union = np.zeros((H, W), bool)
    for r, c in zip(rungs, scene.sphere_centers(3)):
        col, row = project(cam, c)
        assert r.mask[int(row), int(col)]  # the projected centre is inside
        # a pixel is in the mask iff its ray lies inside the cone that the sphere of radius
        # 0.9 subtends at the eye: the angle test, independent of the ray-sphere quadratic
        v = np.asarray(c, float) - o
        dist = np.linalg.norm(v)
        cos_ray = d @ v / dist
        cos_cone = math.cos(math.asin(0.9 / dist))
        clear = np.abs(cos_ray - cos_cone) > 1e-9
        assert np.array_equal(r.mask[clear], (cos_ray > cos_cone)[clear])
        # shrunk by 10%: the mask's area is about 0.81 of the sphere's projection
        assert r.mask.sum() == pytest.approx(0.81 * np.count_nonzero(cos_ray > math.cos(math.asin(1 / dist))),
                                             rel=0.08)
        assert not (union & r.mask).any()
        union |= r.mask
    ground, sky = (next(r.mask for r in regions if r.kind == k) for k in ("ground", "sky"))
    assert not (ground & sky).any() and not (ground & union).any() and not (sky & union).any()
    assert sky[0].all() and ground[-1].all()  # top row sky, bottom row ground
    # the horizon: no row holds both ground and sky pixels next to each other vertically
    assert not (ground[:-1] & sky[1:]).any() and not (sky[:-1] & ground[1:]).any()


def test_layout_from_metadata():
    meta = {"wpt:roughness": "0.1,0.5,0.9", "wpt:rows": "metal,plastic", "wpt:material": "gold,plastic"}
    lay = cmp.layout_from_metadata(meta)
    assert lay.roughness == (0.1, 0.5, 0.9) and lay.rows == ("metal", "plastic")
    assert lay.rung_names()[3] == "plastic r=0.1"
    assert cmp.layout_from_metadata({"wpt:roughness": "0.3", "wpt:rows": "none"}) is None
    assert cmp.layout_from_metadata({}) is None
    with pytest.raises(WptError, match="bad wpt:roughness"):
        cmp.layout_from_metadata({"wpt:roughness": "x", "wpt:rows": "metal"}, "a.exr")


def test_heatmap_image_and_range():
    assert cmp.nice_range(np.array([0.0, 0.03, -0.04])) == 0.05
    assert cmp.nice_range(np.zeros(3)) == 0.001
    assert cmp.nice_range(np.array([0.2])) == 0.2
    v = np.linspace(-1, 1, 64 * 32).reshape(32, 64)
    img = cmp.heatmap_image(v, -0.5, 0.5, cmp.DIVERGING, ["+50%", "0", "-50%"])
    assert img.dtype == np.uint8 and img.shape[0] == 32 and img.shape[1] > 64
    assert tuple(img[0, 0]) == tuple(np.round(cmp.DIVERGING[0] * 255).astype(int))  # clipped low
    assert tuple(img[-1, 63]) == tuple(np.round(cmp.DIVERGING[-1] * 255).astype(int))  # clipped high


# --------------------------------------------------------------------------------------------
# The command on real files
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("render")
    rc = main(["render", "--roughness", "0.1:0.9:3", "--spp", "2", "--resolution", "96x64", "--out", str(out)])
    assert rc == 0
    (exr,) = out.glob("*.exr")
    return exr


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wpt: error: "), err
    return err[0]


def test_render_compared_with_itself(rendered, tmp_path, capsys):
    js = tmp_path / "c.json"
    rc = main(["compare", str(rendered), str(rendered), "--json", str(js), "--max-rel-diff", "0"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "r=0.1" in out and "ground" in out and "sky" in out and "OK:" in out
    data = json.loads(js.read_text())
    names = [r["name"] for r in data["regions"]]
    assert names == ["image", "r=0.1", "r=0.5", "r=0.9", "ground", "sky"]
    assert data["ladder"]["roughness"] == [0.1, 0.5, 0.9]
    for r in data["regions"]:
        assert r["pixels"] > 0
        assert r["mean_diff"] == 0.0 and r["rmse"] == 0.0 and r["stderr"] == 0.0 and r["psnr"] is None
    assert data["exit_status"] == 0 and data["failed"] == []


def _offset_copy(rendered, tmp_path, rung: int, offset: float):
    img, meta = image_io.read_exr(rendered)
    lay = cmp.layout_from_metadata(meta)
    cam = cmp.ladder_camera(3, 1, img.shape[1], img.shape[0])
    mask = cmp.ladder_regions(cam, lay)[rung].mask
    img = img.copy()
    img[mask] *= np.float32(1 + offset)
    p = tmp_path / "offset.exr"
    image_io.write_exr(p, img, {k: v for k, v in meta.items() if k.startswith("wpt:")})
    return p


def test_max_rel_diff_on_offset_image(rendered, tmp_path, capsys):
    cand = _offset_copy(rendered, tmp_path, 1, 0.05)  # +5% on r=0.5
    js = tmp_path / "c.json"
    rc = main(["compare", str(cand), str(rendered), "--max-rel-diff", "0.01", "--json", str(js)])
    out = capsys.readouterr().out
    assert rc == 1
    assert "FAIL" in out and "r=0.5" in out.split("FAIL")[1]
    data = json.loads(js.read_text())
    assert data["failed"] == ["r=0.5"] and data["exit_status"] == 1
    rung = next(r for r in data["regions"] if r["name"] == "r=0.5")
    assert rung["rel_diff"] == pytest.approx(0.05, rel=1e-4)
    assert main(["compare", str(cand), str(rendered), "--max-rel-diff", "0.06"]) == 0
    assert main(["compare", str(cand), str(rendered)]) == 0  # no threshold: figures only


def test_foreign_image_uses_reference_metadata_or_ladder(rendered, tmp_path, capsys):
    img, _ = image_io.read_exr(rendered)
    foreign = tmp_path / "mitsuba.exr"
    image_io.write_exr(foreign, img)  # no wpt metadata, like a Mitsuba render
    assert main(["compare", str(foreign), str(rendered)]) == 0
    assert "from the reference's metadata" in capsys.readouterr().out
    assert main(["compare", str(foreign), str(foreign)]) == 0
    assert "whole image only" in capsys.readouterr().out
    assert main(["compare", str(foreign), str(foreign), "--ladder", "0.1,0.5,0.9"]) == 0
    out = capsys.readouterr().out
    assert "from --ladder" in out and "r=0.9" in out


def test_rgba_half_and_named_channels_accepted(rendered, tmp_path):
    import OpenImageIO as oiio

    img, _ = image_io.read_exr(rendered)
    h, w = img.shape[:2]
    p = tmp_path / "bgra_half.exr"
    spec = oiio.ImageSpec(w, h, 4, oiio.HALF)
    spec.channelnames = ("B", "G", "R", "A")
    pix = np.concatenate([img[:, :, ::-1], np.ones((h, w, 1), np.float32)], axis=2).astype(np.float16)
    out = oiio.ImageOutput.create(str(p))
    assert out.open(str(p), spec) and out.write_image(pix) and out.close()
    back, _ = image_io.read_rgb(p)
    assert np.array_equal(back, img.astype(np.float16).astype(np.float32))
    assert main(["compare", str(p), str(rendered), "--max-rel-diff", "0.01"]) == 0  # half rounding only


def test_refusals_exit_2(rendered, tmp_path, capsys):
    import OpenImageIO as oiio

    img, meta = image_io.read_exr(rendered)
    small = tmp_path / "small.exr"
    image_io.write_exr(small, img[:32, :48])
    assert main(["compare", str(small), str(rendered)]) == 2
    assert "sizes differ" in _one_error_line(capsys)

    grey = tmp_path / "grey.exr"
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], 1, oiio.FLOAT)
    spec.channelnames = ("Y",)
    out = oiio.ImageOutput.create(str(grey))
    assert out.open(str(grey), spec) and out.write_image(img[:, :, :1].copy()) and out.close()
    assert main(["compare", str(grey), str(rendered)]) == 2
    assert "1 channel (Y)" in _one_error_line(capsys)

    assert main(["compare", str(tmp_path / "missing.exr"), str(rendered)]) == 2
    assert "file not found" in _one_error_line(capsys)
    (tmp_path / "junk.exr").write_bytes(b"not an image")
    assert main(["compare", str(tmp_path / "junk.exr"), str(rendered)]) == 2
    _one_error_line(capsys)

    # a 9-rung layout on a 12 x 8 image: the masks are (nearly) empty
    tiny = tmp_path / "tiny.exr"
    image_io.write_exr(tiny, np.ones((8, 12, 3), np.float32))
    assert main(["compare", str(tiny), str(tiny), "--ladder", "0.1:0.9"]) == 2
    assert "too small" in _one_error_line(capsys)

    for flags, words in (
        (["--max-rel-diff", "-1"], "--max-rel-diff"),
        (["--heatmap", str(tmp_path / "h.jpg")], "must end in .png"),
        (["--json", str(tmp_path / "nope" / "c.json")], "does not exist"),
        (["--rows", "metal"], "--rows needs --ladder"),
        (["--ladder", "0.9:0.1"], "decreasing"),
        (["--shrink", "1"], "--shrink"),
    ):
        assert main(["compare", str(rendered), str(rendered), *flags]) == 2, flags
        assert words in _one_error_line(capsys), flags


def test_heatmap_written_and_flip_note(rendered, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cmp, "flip_available", lambda: False)
    cand = _offset_copy(rendered, tmp_path, 0, -0.2)
    heat = tmp_path / "heat.png"
    assert main(["compare", str(cand), str(rendered), "--heatmap", str(heat), "--heatmap-range", "0.5"]) == 0
    cap = capsys.readouterr()
    assert "flip-evaluator is not installed" in cap.err
    assert f"heatmap: {heat}" in cap.out and "±50%" in cap.out
    pix, _ = image_io.read_rgb(heat)
    assert pix.shape[0] == 64 and pix.shape[1] > 96
    assert not (tmp_path / "heat_flip.png").exists()


def test_help_mentions_noise_assumption_and_flip(capsys):
    assert main(["--help"]) == 0
    assert "compare" in capsys.readouterr().out
    assert main(["compare", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "independent" in text and "FLIP" in text
    if not cmp.flip_available():
        assert "flip-evaluator is not installed" in text
