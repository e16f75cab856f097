"""EXR/PNG writing and reading: exact round trips, metadata types, atomic writes, errors."""

from __future__ import annotations

import numpy as np
import pytest

from wpt.errors import WptError
from wpt.io import images as image_io


def noise(h=7, w=5, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.random((h, w, 3)) * 4.0 - 0.5).astype(np.float32)


def test_exr_round_trip_bitwise(tmp_path):
    img = noise()
    img[0, 0] = (1e-30, 65504.0 * 4, 3.0e38)  # values half floats could not hold
    p = tmp_path / "a.exr"
    image_io.write_exr(p, img, {"wpt:ndf": "ggx"})
    back, meta = image_io.read_exr(p)
    assert back.dtype == np.float32 and back.shape == img.shape
    assert np.array_equal(back.view(np.uint32), img.view(np.uint32))
    assert meta["compression"] == "zip"


def test_exr_metadata_types(tmp_path):
    p = tmp_path / "m.exr"
    meta = {
        "wpt:ndf": "trowbridge_reitz",
        "wpt:spp": 64,
        "wpt:seed": 2**31 - 1,
        "wpt:roughness": "0.1,0.2,0.30000000000000004",
        "wpt:render_seconds": 0.35,  # floats are stored as their exact repr
        "wpt:big": 2**40,  # beyond int32: stored as text
        "wpt:flag": True,
    }
    image_io.write_exr(p, noise(), meta)
    _, back = image_io.read_exr(p)
    assert back["wpt:ndf"] == "trowbridge_reitz"
    assert back["wpt:spp"] == 64 and isinstance(back["wpt:spp"], int)
    assert back["wpt:seed"] == 2**31 - 1
    assert back["wpt:roughness"] == "0.1,0.2,0.30000000000000004"
    assert back["wpt:render_seconds"] == "0.35" and float(back["wpt:render_seconds"]) == 0.35
    assert back["wpt:big"] == str(2**40)
    assert back["wpt:flag"] == "True"


def test_png_preview(tmp_path):
    img = np.zeros((2, 4, 3), np.float32)
    img[0] = [[0.0] * 3, [0.5] * 3, [1.0] * 3, [7.0] * 3]
    img[1] = [[-1.0] * 3, [0.0031308] * 3, [0.18] * 3, [np.nan] * 3]
    p = tmp_path / "a.png"
    image_io.write_png_preview(p, img)
    back, _ = image_io.read_exr(p)  # OIIO reads any format; returns float in [0, 1]
    got = np.round(back[:, :, 0] * 255).astype(int)
    expected = [[0, 188, 255, 255], [0, 10, 118, 0]]
    assert got.tolist() == expected
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_srgb_encode_matches_formula():
    x = np.linspace(0, 1, 101)
    y = image_io.srgb_encode(x)
    ref = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    np.testing.assert_allclose(y, ref)


def test_write_replaces_existing_file(tmp_path):
    p = tmp_path / "a.exr"
    image_io.write_exr(p, noise(seed=1), {})
    image_io.write_exr(p, noise(seed=2), {})
    back, _ = image_io.read_exr(p)
    assert np.array_equal(back, noise(seed=2))
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.exr"]


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch, exc):
    real = image_io._write_image

    def half_then_fail(tmp, final, pixels, fmt, attrs):
        real(tmp, final, pixels, fmt, attrs)  # a complete temp file exists at this point
        raise exc("stop")

    monkeypatch.setattr(image_io, "_write_image", half_then_fail)
    with pytest.raises(exc):
        image_io.write_exr(tmp_path / "a.exr", noise(), {})
    assert list(tmp_path.iterdir()) == []


def test_interrupted_overwrite_keeps_old_file(tmp_path, monkeypatch):
    p = tmp_path / "a.exr"
    image_io.write_exr(p, noise(seed=1), {})

    def fail(*a):
        raise KeyboardInterrupt

    monkeypatch.setattr(image_io, "_write_image", fail)
    with pytest.raises(KeyboardInterrupt):
        image_io.write_exr(p, noise(seed=2), {})
    back, _ = image_io.read_exr(p)
    assert np.array_equal(back, noise(seed=1))
    assert [x.name for x in tmp_path.iterdir()] == ["a.exr"]


def test_errors_name_the_path(tmp_path):
    missing_dir = tmp_path / "no" / "such" / "a.exr"
    with pytest.raises(WptError, match="a.exr"):
        image_io.write_exr(missing_dir, noise(), {})
    with pytest.raises(WptError, match="b.exr"):
        image_io.read_exr(tmp_path / "b.exr")
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an exr file")
    with pytest.raises(WptError, match="bad.exr"):
        image_io.read_exr(bad)
    with pytest.raises(WptError, match="shape"):
        image_io.write_exr(tmp_path / "c.exr", np.zeros((4, 4), np.float32), {})
