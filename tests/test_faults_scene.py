"""Hostile scene files and sizes: each is a one-line WptError naming the file and the key (the CLI:
exit 2, one ``wpt: error:`` line, nothing written), never a traceback, a hang or inf pixels.

Paths that are not regular files (a directory, a FIFO, a symbolic link loop, a device), TOML
nested too deeply, a byte-order mark (accepted), an up vector along the view, a light of zero
area, numbers beyond float32, and the caps of :mod:`wpt.limits` (spp, rungs, rows, depths, image
size, memory)."""

from __future__ import annotations

import contextlib
import os
import re
import signal

import numpy as np
import pytest

from wpt import limits
from wpt import scene as sc
from wpt.cli import main
from wpt.errors import WptError
from wpt.scene import validate

SCENE = """
[camera]
origin = [0, 1, 5]
target = [0, 1, 0]
width = 16
height = 12

[environment]
radiance = 0.5

[materials.m]
kind = "diffuse"

[[objects]]
type = "plane"
size = 4
material = "m"

[[lights]]
type = "quad"
center = [0, 3, 0]
size = 1
normal = [0, -1, 0]
radiance = 2
"""

FLAT_QUAD_OBJ = """v -1 0 -1
v 1 0 -1
v 1 0 1
v -1 0 1
f 1 3 2
f 1 4 3
"""

MESH_LIGHT = """
[[lights]]
type = "mesh"
file = "light.obj"
radiance = 1
"""


def write(tmp_path, text, name="scene.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def with_key(text: str, table: str, line: str) -> str:
    """``text`` with ``line`` added at the top of its first ``[table]`` (or ``[[table]]``)."""
    for head in (f"[{table}]\n", f"[[{table}]]\n"):
        if head in text:
            return text.replace(head, head + line + "\n", 1)
    raise AssertionError(table)


def replace_key(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


@contextlib.contextmanager
def no_hang(seconds: int = 20):
    """Fail (not hang) if the body blocks, as an open() of a FIFO would."""
    def alarm(signum, frame):
        raise AssertionError(f"blocked for {seconds} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def cli_error(capsys, tmp_path, argv) -> str:
    """Run ``wpt render ARGV --out OUT`` in-process; check exit 2, one error line, nothing written."""
    out = tmp_path / "out"
    with no_hang():
        status = main(["render", *argv, "--out", str(out)])
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert status == 2, captured.err
    assert len(lines) == 1 and lines[0].startswith("wpt: error: "), captured.err
    assert "Traceback" not in captured.err
    assert not out.exists() or not any(out.iterdir())
    return lines[0]


# ------------------------------------------------------------------------------------------
# The file itself
# ------------------------------------------------------------------------------------------


def _fifo(tmp_path):
    p = tmp_path / "fifo.toml"
    os.mkfifo(p)
    return p


def _loop(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.symlink_to(b)
    b.symlink_to(a)
    return a


def _dangling(tmp_path):
    p = tmp_path / "dangling.toml"
    p.symlink_to(tmp_path / "nowhere.toml")
    return p


def _directory(tmp_path):
    p = tmp_path / "dir.toml"
    p.mkdir()
    return p


NOT_REGULAR = {
    "directory": (_directory, "scene file is a directory"),
    "fifo": (_fifo, "scene file is not a regular file (a FIFO)"),
    "symlink loop": (_loop, "scene file is a symbolic link loop"),
    "dangling symlink": (_dangling, "scene file not found (a symbolic link to a missing file)"),
}


@pytest.mark.parametrize("kind", list(NOT_REGULAR))
def test_a_scene_path_that_is_not_a_regular_file_says_what_it_is(tmp_path, capsys, kind):
    make, message = NOT_REGULAR[kind]
    p = make(tmp_path)
    with no_hang(), pytest.raises(WptError) as e:
        sc.load_scene(p)
    assert str(e.value) == f"{p}: {message}"
    assert cli_error(capsys, tmp_path, ["--scene", str(p)]) == f"wpt: error: {p}: {message}"


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_a_device_as_scene_file_is_not_read(tmp_path, capsys):
    with no_hang():
        line = cli_error(capsys, tmp_path, ["--scene", "/dev/zero"])
    assert line == "wpt: error: /dev/zero: scene file is not a regular file (a character device)"


def test_a_mesh_file_that_is_a_fifo_does_not_block(tmp_path):
    os.mkfifo(tmp_path / "light.obj")
    with no_hang(), pytest.raises(WptError, match=r"light\.obj.*mesh file is not a regular file \(a FIFO\)"):
        sc.load_scene(write(tmp_path, SCENE + MESH_LIGHT))


def test_a_scene_file_beyond_the_size_cap_is_not_read(tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "MAX_SCENE_FILE_BYTES", 100)
    p = write(tmp_path, SCENE)
    with pytest.raises(WptError, match=f"^{p}: scene file is larger than the maximum 100 bytes$"):
        sc.load_scene(p)


def test_a_scene_file_that_is_not_utf8_is_one_error(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(SCENE.replace('"m"', '"caf\xe9"').encode("latin-1"))
    with pytest.raises(WptError, match="not UTF-8"):
        sc.load_scene(p)


@pytest.mark.parametrize("value", ["[" * 1000 + "]" * 1000, "{a = " * 1000 + "1" + "}" * 1000])
def test_toml_nested_too_deeply_is_one_error(tmp_path, capsys, value):
    p = write(tmp_path, SCENE + f"\nx = {value}\n")
    with pytest.raises(WptError, match=f"^{p}: invalid TOML \\(arrays or inline tables nested too deeply\\)$"):
        sc.load_scene(p)
    assert "nested too deeply" in cli_error(capsys, tmp_path, ["--scene", str(p)])


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    plain = sc.load_scene(write(tmp_path, SCENE, "a.toml"))
    p = tmp_path / "b.toml"
    p.write_bytes(b"\xef\xbb\xbf" + SCENE.encode())
    bom = sc.load_scene(p)
    assert sc.spec_digest(bom) == sc.spec_digest(plain.__class__(**{**plain.__dict__, "name": "b"}))


# ------------------------------------------------------------------------------------------
# Values
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("up", ["[0, 0, -1]", "[0, 0, 3]", "[0, 0, 0]"])
def test_the_up_vector_error_names_the_file(tmp_path, up):
    p = write(tmp_path, with_key(SCENE, "camera", f"up = {up}"))
    with pytest.raises(WptError, match=f"^{p}: 'camera.up' .*(parallel to the viewing direction|zero length)"):
        sc.load_scene(p)


def test_a_light_of_zero_area_is_rejected_like_a_quad_of_size_zero(tmp_path):
    with pytest.raises(WptError, match=r"'lights\[0\].size' must be > 0"):
        sc.load_scene(write(tmp_path, replace_key(SCENE, "size = 1\n", "size = 0\n")))
    with pytest.raises(WptError, match=r"'lights\[0\]' has zero area"):  # > 0, but 0 in float32
        sc.load_scene(write(tmp_path, replace_key(SCENE, "size = 1\n", "size = 1e-30\n")))
    (tmp_path / "light.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")  # collinear
    scene = SCENE + MESH_LIGHT
    with pytest.raises(WptError, match=r"scene\.toml: 'lights\[1\]' has zero area"):
        sc.load_scene(write(tmp_path, scene))
    (tmp_path / "light.obj").write_text(FLAT_QUAD_OBJ)
    assert len(sc.load_scene(write(tmp_path, scene)).area_lights) == 2
    flattened = with_key(scene.replace('file = "light.obj"', 'file = "light.obj"\nscale = [0, 1, 1]'),
                         "camera", "")
    with pytest.raises(WptError, match=r"'lights\[1\]' has zero area"):
        sc.load_scene(write(tmp_path, flattened))


FLOAT32_KEYS = [
    ("environment.radiance", lambda t, x: replace_key(t, "radiance = 0.5", f"radiance = {x}")),
    ("camera.origin", lambda t, x: replace_key(t, "origin = [0, 1, 5]", f"origin = [0, {x}, 5]")),
    ("camera.fov", lambda t, x: with_key(t, "camera", f"fov = {x}")),
    ("lights[0].radiance", lambda t, x: replace_key(t, "radiance = 2", f"radiance = [1, {x}, 1]")),
    ("lights[0].center", lambda t, x: replace_key(t, "center = [0, 3, 0]", f"center = [0, {x}, 0]")),
    ("objects[0].size", lambda t, x: replace_key(t, "size = 4", f"size = [4, {x}]")),
    ("materials.m.base", lambda t, x: with_key(t, "materials.m", f"base = {x}")),
]


@pytest.mark.parametrize("value", ["1e39", "-1e39", "1" + "0" * 40, "1" + "0" * 400])
@pytest.mark.parametrize("key, edit", FLOAT32_KEYS, ids=[k for k, _ in FLOAT32_KEYS])
def test_numbers_beyond_float32_are_rejected_naming_the_key(tmp_path, key, edit, value):
    p = write(tmp_path, edit(SCENE, value))
    with pytest.raises(WptError, match=f"^{re.escape(str(p))}: '{re.escape(key)}' .*float32 range") as e:
        sc.load_scene(p)
    assert "\n" not in str(e.value) and len(str(e.value)) < 300


def test_integers_of_thousands_of_digits_are_one_short_error(tmp_path):
    p = write(tmp_path, replace_key(SCENE, "radiance = 0.5", "radiance = " + "9" * 4000))
    with pytest.raises(WptError, match=r"'environment.radiance' 999999999999\.\.\.\(4000 digits\) is outside"):
        sc.load_scene(p)
    p = write(tmp_path, replace_key(SCENE, "radiance = 0.5", "radiance = " + "9" * 5000))
    with pytest.raises(WptError, match="invalid TOML .*digits"):
        sc.load_scene(p)


def test_float32_limits_of_materials_and_render_values(tmp_path):
    conductor = SCENE.replace('kind = "diffuse"', 'eta = 1e39\nk = 1')
    with pytest.raises(WptError, match=r"'materials\.m\.eta' .*float32 range"):
        sc.load_scene(write(tmp_path, conductor))
    plastic = SCENE.replace('kind = "diffuse"', 'kind = "plastic"\ncoat_ior = 1e39')
    with pytest.raises(WptError, match=r"'materials\.m\.coat_ior' .*float32 range"):
        sc.load_scene(write(tmp_path, plastic))
    # the largest float32 itself is a valid radiance
    s = sc.load_scene(write(tmp_path, replace_key(SCENE, "radiance = 0.5", "radiance = 3.4028234663852886e38")))
    assert np.isfinite(np.float32(s.env_radiance[0]))


def test_vertices_beyond_float32_are_rejected(tmp_path):
    big = replace_key(SCENE, "center = [0, 3, 0]", "center = [0, 3e38, 0]")
    with pytest.raises(WptError, match=r"'lights\[0\]' reaches outside the float32 range"):
        sc.load_scene(write(tmp_path, replace_key(big, "size = 1\n", "size = 1e38\n")))
    (tmp_path / "light.obj").write_text(FLAT_QUAD_OBJ)
    mesh = SCENE + MESH_LIGHT.replace('file = "light.obj"', 'file = "light.obj"\nscale = 3e38\ntranslate = [3e38, 0, 0]')
    with pytest.raises(WptError, match=r"light\.obj.*outside the float32 range"):
        sc.load_scene(write(tmp_path, mesh))


# ------------------------------------------------------------------------------------------
# Size caps
# ------------------------------------------------------------------------------------------


def test_spp_is_capped_at_the_kernels_int32(tmp_path, capsys):
    assert validate.check_spp(limits.MAX_SPP) == limits.MAX_SPP
    with pytest.raises(WptError, match=f"^spp {limits.MAX_SPP + 1} is more than the maximum {limits.MAX_SPP}$"):
        validate.check_spp(limits.MAX_SPP + 1)
    line = cli_error(capsys, tmp_path, ["--spp", "99999999999999999999"])
    assert line == f"wpt: error: spp 99999999999999999999 is more than the maximum {limits.MAX_SPP}"
    p = write(tmp_path, with_key(SCENE, "camera", "") + "\n[render]\nspp = 99999999999999999999\n")
    with pytest.raises(WptError, match=f"^{p}: render.spp: spp 99999999999999999999 is more than the maximum"):
        sc.load_scene(p)
    with pytest.raises(WptError, match="is more than the maximum"):
        sc.with_render_settings(sc.load_scene(write(tmp_path, SCENE)), spp=2**40)


@pytest.mark.parametrize("key", ["max_depth", "rr_depth"])
def test_path_depths_are_capped(tmp_path, key):
    p = write(tmp_path, SCENE + f"\n[render]\n{key} = {2**40}\n")
    with pytest.raises(WptError, match=f"^{p}: 'render.{key}' {2**40} is more than the maximum {limits.MAX_DEPTH}$"):
        sc.load_scene(p)


def test_a_roughness_range_is_capped_before_its_list_is_built(monkeypatch):
    def no_list(x):
        raise AssertionError("the list was built")

    monkeypatch.setattr(validate, "_decimal_round", no_list)
    for text in ("0.1:0.9:1000000", "0:1:99999999999999999999"):
        with pytest.raises(WptError, match=f"number of roughness values .* is more than the maximum {limits.MAX_RUNGS}"):
            validate.parse_roughness(text)
    with pytest.raises(WptError, match=r"roughness 1000000000\.0 is outside \[0, 1\]"):
        validate.parse_roughness("0:1e9")
    with pytest.raises(WptError, match="is more than the maximum"):
        validate.parse_roughness(",".join(["0.5"] * (limits.MAX_RUNGS + 1)))


def test_roughness_lists_and_rows_are_capped(tmp_path):
    monkey = validate.parse_roughness(f"0:1:{limits.MAX_RUNGS}")
    assert len(monkey) == limits.MAX_RUNGS
    with pytest.raises(WptError, match="number of roughness values 513 is more than the maximum 512"):
        validate.check_roughness([0.5] * (limits.MAX_RUNGS + 1))
    with pytest.raises(WptError, match=f"number of rows {limits.MAX_ROWS + 1} is more than the maximum"):
        validate.check_rows(["metal"] * (limits.MAX_ROWS + 1))
    values = ", ".join(["0.5"] * (limits.MAX_RUNGS + 1))
    for ladder in (f"roughness = [{values}]", 'roughness = "0.1:0.9:1000000"'):
        p = write(tmp_path, f"[ladder]\n{ladder}\n")
        with pytest.raises(WptError, match=f"^{p}: ladder.roughness: number of roughness values"):
            sc.load_scene(p)


def test_a_ladder_too_large_for_the_memory_is_one_error(monkeypatch):
    monkeypatch.setattr(limits, "available_memory", lambda: 4 * limits.LADDER_SPHERE_BYTES)
    with pytest.raises(WptError, match="^a ladder of 9 x 1 spheres needs about .* of memory; this machine has"):
        sc.default_ladder("ggx")


@pytest.mark.parametrize("width, height, word", [
    (10_000_000_000, 12, "'camera.width' 10000000000 is more than the maximum 65536"),
    (16, 10_000_000_000, "'camera.height' 10000000000 is more than the maximum 65536"),
    (65536, 65536, "camera.width x camera.height: image of 65536x65536 = 4294967296 pixels is more than"),
])
def test_the_scene_cameras_size_is_capped(tmp_path, capsys, width, height, word):
    text = replace_key(replace_key(SCENE, "width = 16", f"width = {width}"), "height = 12", f"height = {height}")
    p = write(tmp_path, text)
    with pytest.raises(WptError) as e:
        sc.load_scene(p)
    assert str(e.value).startswith(f"{p}: {word}")
    assert word in cli_error(capsys, tmp_path, ["--scene", str(p)])


def test_the_scene_cameras_memory_is_checked_at_its_final_size(tmp_path, monkeypatch, capsys):
    # checked once --resolution has had its say: a large camera rendered small is fine
    monkeypatch.setattr(limits, "available_memory", lambda: 2**20)
    p = write(tmp_path, replace_key(SCENE, "width = 16", "width = 4096"))
    scene = sc.load_scene(p)
    assert sc.with_resolution(scene, 16, 8).camera.width == 16
    assert "image of 4096x12 needs about" in cli_error(capsys, tmp_path, ["--scene", str(p)])


def test_with_resolution_is_capped(tiny_ladder):
    with pytest.raises(WptError, match="resolution width 1000000 is more than the maximum 65536 pixels"):
        sc.with_resolution(tiny_ladder, 10**6, 10)
    assert sc.with_resolution(tiny_ladder, 8, 4).camera.width == 8
