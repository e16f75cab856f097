"""``wpt render``: flag validation, file names, metadata, atomic output, and end-to-end renders.

The first part replaces :func:`wpt.render.renderer.render` by a stand-in so that it tests the command
line alone; the last part ("End to end") runs the real renderer at tiny sizes.
"""

from __future__ import annotations

import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_ROUGHNESS, build_tiny_ladder, project, projected_radius

from wpt import cli
from wpt import scene as sc
from wpt.io import images as image_io
from wpt.io import outputs

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
TINY_ARGS = ["--roughness", "0.1:0.9:3", "--spp", "4", "--resolution", "96x64"]


def run(argv, capsys):
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def files_in(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


# ------------------------------------------------------------------------------------------
# A stand-in renderer (tests the CLI without Warp kernels)
# ------------------------------------------------------------------------------------------


@pytest.fixture
def fake_render(monkeypatch):
    """Install a fake ``wpt.render.renderer`` module; returns the list of scenes it was asked to render."""
    calls = []

    def render(scene, *, threads=None, device="cpu", progress=False, accel="auto"):
        calls.append(dict(scene=scene, threads=threads, device=device, progress=progress, accel=accel))
        h, w = scene.camera.height, scene.camera.width
        img = np.zeros((h, w, 3), np.float32)
        img[..., 0] = np.linspace(0, 2, w, dtype=np.float32)[None, :]
        img[..., 1] = scene.seed
        img[..., 2] = scene.spp
        return types.SimpleNamespace(image=img, seconds=0.25, compile_seconds=0.5)

    mod = types.ModuleType("wpt.render.renderer")
    mod.render = render
    monkeypatch.setitem(sys.modules, "wpt.render.renderer", mod)
    return calls


# ------------------------------------------------------------------------------------------
# Help and argument parsing
# ------------------------------------------------------------------------------------------


def render_actions():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices["render"]._actions


def test_every_flag_has_help_ending_in_a_period():
    for action in render_actions():
        if action.dest == "help":
            continue
        assert action.help and action.help.endswith("."), action.option_strings


def test_documented_flags():
    flags = {s for a in render_actions() for s in a.option_strings}
    assert {"--ndf", "--roughness", "--spp", "--seed", "--sampler", "--masking", "--material", "--rows",
            "--scene", "--out", "--threads", "--device", "--resolution", "--progress"} <= flags


def test_help_lists_registry_names():
    from wpt import names
    assert cli.NDF_NAMES_HELP == ", ".join(names.NDFS)
    assert cli.SAMPLER_NAMES_HELP == ", ".join(names.SAMPLERS)
    assert cli.MASKING_NAMES_HELP == ", ".join(names.MASKINGS)
    assert cli.MATERIAL_NAMES_HELP == ", ".join(sc.LADDER_MATERIALS)


def test_help_exits_0(capsys):
    rc, out, _ = run(["render", "--help"], capsys)
    assert rc == 0 and "--roughness" in out and "(default: 0.1:0.9" in out
    rc, out, _ = run(["--help"], capsys)
    assert rc == 0 and "render" in out


def test_help_does_not_import_warp():
    code = ("import sys; from wpt.cli import main; rc = main(['render', '--help']); "
            "assert 'warp' not in sys.modules and 'wpt.render.renderer' not in sys.modules; sys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_python_dash_m(tmp_path):
    r = subprocess.run([sys.executable, "-m", "wpt", "render", "--spp", "0"], cwd=tmp_path,
                       capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 2
    assert r.stderr.strip() == "wpt: error: spp must be a positive integer (got 0)"
    assert r.stdout == "" and not (tmp_path / "outputs").exists()


def test_python_dash_m_renders_and_exits_0(tmp_path):
    """``python -m wpt`` ends with os._exit after main (wpt.cli.entry): the status, the printed
    paths and the files are all there."""
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "wpt", "render", "--spp", "1", "--resolution", "16x8", "--roughness",
                        "0.5", "--out", str(out)], cwd=tmp_path, capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    paths = [Path(p) for p in r.stdout.split()]
    assert sorted(p.suffix for p in paths) == [".exr", ".png"] and all(p.is_file() for p in paths)


@pytest.mark.parametrize("argv", [["render", "--spp", "x"], ["render", "--bogus"], ["render", "--device", "tpu"],
                                  [], ["paint"]])
def test_argparse_usage_errors_exit_2(argv, capsys):
    rc, out, _ = run(argv, capsys)
    assert rc == 2 and out == ""


# ------------------------------------------------------------------------------------------
# Validation errors: exit 2, one line naming the bad value, nothing written
# ------------------------------------------------------------------------------------------

BAD = [
    (["--ndf", "foo"], ["'foo'", "ggx"]),
    (["--ndf", "ggx,nope"], ["'nope'"]),
    (["--ndf", "ggx,,phong"], ["empty"]),
    (["--material", "tin"], ["'tin'", "gold"]),
    (["--sampler", "bogus"], ["'bogus'", "vndf"]),
    (["--ndf", "phong", "--sampler", "vndf"], ["'vndf'", "'phong'", "dcos"]),
    (["--ndf", "all", "--sampler", "vndf"], ["'vndf'", "'phong'"]),
    (["--masking", "smith"], ["'smith'", "height-correlated"]),
    (["--roughness", "1.5"], ["1.5"]),
    (["--roughness", "-0.1"], ["-0.1"]),
    (["--roughness", "0.1,2"], ["2"]),
    (["--roughness", "0.9:0.1"], ["0.9:0.1"]),
    (["--roughness", "a:b"], ["'a'"]),
    (["--roughness", "0.1:0.9:0"], ["0.1:0.9:0"]),
    (["--roughness", "0.1:0.95"], ["0.1:0.95"]),
    (["--spp", "0"], ["spp", "0"]),
    (["--spp", "-4"], ["spp", "-4"]),
    (["--seed", "-1"], ["seed", "-1"]),
    (["--rows", "metal,wood"], ["'wood'"]),
    (["--resolution", "0x5"], ["0x5"]),
    (["--resolution", "axb"], ["axb"]),
    (["--threads", "0"], ["threads", "0"]),
    (["--scene", "missing.toml"], ["missing.toml"]),
    (["--scene", str(SCENES / "furnace.toml"), "--rows", "plastic"], ["furnace.toml", "ladder"]),
    (["--scene", str(SCENES / "furnace.toml"), "--material", "silver"], ["furnace.toml", "ladder"]),
]


@pytest.mark.parametrize("args, words", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input(tmp_path, capsys, args, words):
    out_dir = tmp_path / "out"
    rc, out, err = run(["render", *args, "--out", str(out_dir)], capsys)
    assert rc == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("wpt: error: "), err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out_dir.exists()


def test_bad_scene_file_key(tmp_path, capsys):
    p = tmp_path / "x.toml"
    p.write_text((SCENES / "furnace.toml").read_text().replace("roughness = 0.7", "roughnes = 0.7"))
    rc, out, err = run(["render", "--scene", str(p), "--out", str(tmp_path / "out")], capsys)
    assert rc == 2 and out == ""
    assert err.strip() == (f"wpt: error: {p}: unknown key 'materials.white.roughnes' (allowed: kind, preset, eta, "
                           "k, fresnel, ndf, roughness, alpha, sampler, masking, base, coat_ior, multiscatter, "
                           "anisotropy, alpha_x, alpha_y); did you mean 'roughness'?")
    assert files_in(tmp_path) == ["x.toml"]


def test_bad_mesh_in_scene(tmp_path, capsys):
    p = tmp_path / "m.toml"
    p.write_text('[camera]\norigin = [0, 0, 3]\ntarget = [0, 0, 0]\n[materials.a]\n'
                 '[[objects]]\ntype = "mesh"\nfile = "gone.obj"\nmaterial = "a"\n')
    rc, _, err = run(["render", "--scene", str(p), "--out", str(tmp_path / "out")], capsys)
    assert rc == 2 and "gone.obj" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    rc, out, err = run(["render", "--out", str(blocker / "sub")], capsys)
    assert rc == 2 and out == "" and "file.txt" in err and len(err.splitlines()) == 1
    rc, _, err = run(["render", "--out", str(blocker)], capsys)
    assert rc == 2 and "not a folder" in err
    assert files_in(tmp_path) == ["file.txt"]


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root can write anywhere")
def test_read_only_output_folder(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        rc, _, err = run(["render", "--out", str(ro)], capsys)
    finally:
        ro.chmod(0o700)
    assert rc == 2 and "not writable" in err and files_in(ro) == []


def test_cuda_without_device(tmp_path, capsys):
    from wpt import _warp

    _warp.init()
    import warp as wp

    if wp.get_cuda_device_count() > 0:
        pytest.skip("a CUDA device is present")
    rc, _, err = run(["render", "--device", "cuda", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "cuda" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------------------
# Output names, metadata, atomic writes (stand-in renderer)
# ------------------------------------------------------------------------------------------


def test_default_output_name():
    assert outputs.output_stem(sc.default_ladder(), None) == "ladder_ggx_r0.1-0.9x9_gold_vndf_hc_64spp_s0"
    s = sc.default_ladder("phong", (0.1, 0.5, 0.9), material="silver", rows=("metal", "plastic"),
                          masking="vcavity", spp=4, seed=3)
    assert outputs.output_stem(s, (96, 64)) == "ladder_phong_r0.1-0.9x3_silver-plastic_dcos_vc_4spp_s3_96x64"
    assert outputs.roughness_tag((0.1, 0.2, 0.9)) == "r0.1_0.2_0.9"
    assert outputs.roughness_tag((0.5,)) == "r0.5"
    assert outputs.roughness_tag((0.1, 0.2, 0.3, 0.4, 0.5, 0.9)).startswith("r0.1-0.9x6-")
    assert outputs.output_stem(sc.load_scene(SCENES / "furnace.toml"), None) == "furnace_ggx_vndf_hc_64spp_s0"


def test_render_writes_exr_png_and_metadata(tmp_path, capsys, fake_render):
    out_dir = tmp_path / "out"
    rc, out, err = run(["render", *TINY_ARGS, "--seed", "5", "--threads", "2", "--out", str(out_dir)], capsys)
    assert rc == 0, err
    stem = "ladder_ggx_r0.1-0.9x3_gold_vndf_hc_4spp_s5_96x64"
    exr, png = out_dir / f"{stem}.exr", out_dir / f"{stem}.png"
    assert out.splitlines() == [str(exr), str(png)]
    assert files_in(out_dir) == [exr.name, png.name]  # no temp or probe files left
    (call,) = fake_render
    assert call["threads"] == 2 and call["device"] == "cpu" and call["progress"] is False
    assert call["accel"] == "auto"
    assert (call["scene"].camera.width, call["scene"].camera.height) == (96, 64)
    img, meta = image_io.read_exr(exr)
    assert img.shape == (64, 96, 3) and np.all(img[..., 1] == 5) and np.all(img[..., 2] == 4)
    assert meta["wpt:version"] == "0.1.0"
    assert meta["wpt:ndf"] == "ggx"
    assert meta["wpt:roughness"] == "0.1,0.5,0.9"
    assert meta["wpt:alpha"] == ",".join(repr(r**2) for r in TINY_ROUGHNESS)
    assert meta["wpt:sampler"] == "vndf" and meta["wpt:masking"] == "height-correlated"
    assert meta["wpt:spp"] == 4 and meta["wpt:seed"] == 5
    assert meta["wpt:render_seconds"] == "0.25" and meta["wpt:compile_seconds"] == "0.5"
    assert meta["wpt:scene"] == "ladder (built-in)"
    assert meta["wpt:material"] == "gold" and meta["wpt:rows"] == "metal"
    assert meta["wpt:scene_digest"] == sc.spec_digest(call["scene"])
    assert meta["compression"] == "zip"
    preview, _ = image_io.read_exr(png)
    assert preview.shape == (64, 96, 3)


def test_progress_flag(tmp_path, capsys, fake_render):
    rc, _, _ = run(["render", *TINY_ARGS, "--progress", "--out", str(tmp_path)], capsys)
    assert rc == 0 and fake_render[0]["progress"] is True


def test_default_threads_is_cpu_count(tmp_path, capsys, fake_render):
    run(["render", *TINY_ARGS, "--out", str(tmp_path)], capsys)
    assert fake_render[0]["threads"] == (os.cpu_count() or 1)


def test_ndf_all(tmp_path, capsys, fake_render):
    from wpt import names
    rc, out, _ = run(["render", "--ndf", "all", *TINY_ARGS, "--out", str(tmp_path)], capsys)
    assert rc == 0
    assert [c["scene"].ladder.ndf for c in fake_render] == list(names.NDFS)
    assert [c["scene"].materials[0].sampler for c in fake_render] == [names.default_sampler(n) for n in names.NDFS]
    paths = out.splitlines()
    assert len(paths) == 2 * len(names.NDFS) + 2 == len(set(paths))  # + the contact sheet (wpt.analysis.sheet)
    assert Path(paths[-2]).name.startswith("sheet_ladder_all_")
    assert all(Path(p).exists() for p in paths)


def test_scene_file_via_cli(tmp_path, capsys, fake_render):
    rc, out, _ = run(["render", "--scene", str(SCENES / "furnace.toml"), "--spp", "2", "--resolution", "16x16",
                      "--ndf", "beckmann,ggx", "--out", str(tmp_path)], capsys)
    assert rc == 0
    names = [Path(p).name for p in out.splitlines()]
    tag = outputs.file_tag((SCENES / "furnace.toml").read_bytes())  # the file's digest: see test_faults_render
    assert names == [f"furnace-{tag}_beckmann_vndf_hc_2spp_s0_16x16.exr", f"furnace-{tag}_beckmann_vndf_hc_2spp_s0_16x16.png",
                     f"furnace-{tag}_ggx_vndf_hc_2spp_s0_16x16.exr", f"furnace-{tag}_ggx_vndf_hc_2spp_s0_16x16.png",
                     f"sheet_furnace-{tag}_beckmann+ggx_vndf_hc_2spp_s0_16x16.exr",
                     f"sheet_furnace-{tag}_beckmann+ggx_vndf_hc_2spp_s0_16x16.png"]
    _, meta = image_io.read_exr(tmp_path / names[0])
    assert meta["wpt:scene"] == str(SCENES / "furnace.toml") and meta["wpt:material"] == "white"
    assert meta["wpt:roughness"] == "0.7" and meta["wpt:rows"] == "none"


def test_ladder_scene_file_same_as_default(tmp_path, capsys, fake_render):
    run(["render", *TINY_ARGS, "--out", str(tmp_path / "a")], capsys)
    run(["render", "--scene", str(SCENES / "ladder.toml"), *TINY_ARGS, "--out", str(tmp_path / "b")], capsys)
    a, b = fake_render
    assert sc.spec_digest(a["scene"]) == sc.spec_digest(b["scene"])
    tag = outputs.file_tag((SCENES / "ladder.toml").read_bytes())  # names differ only by the file's tag
    assert files_in(tmp_path / "a") == [n.replace(f"ladder-{tag}_", "ladder_") for n in files_in(tmp_path / "b")]


def test_interrupt_writes_nothing(tmp_path, capsys, fake_render, monkeypatch):
    def interrupted(scene, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(sys.modules["wpt.render.renderer"], "render", interrupted)
    rc, out, err = run(["render", *TINY_ARGS, "--out", str(tmp_path / "o")], capsys)
    assert rc == 130 and out == ""
    assert err.strip() == "wpt: interrupted; nothing written"
    assert files_in(tmp_path / "o") == []


def test_interrupt_during_write_leaves_no_partial_exr(tmp_path, capsys, fake_render, monkeypatch):
    real = image_io._write_image

    def write_then_interrupt(tmp, final, *a):
        real(tmp, final, *a)
        raise KeyboardInterrupt

    monkeypatch.setattr(image_io, "_write_image", write_then_interrupt)
    rc, _, err = run(["render", *TINY_ARGS, "--out", str(tmp_path / "o")], capsys)
    assert rc == 130 and "nothing written" in err
    assert files_in(tmp_path / "o") == []


def test_interrupt_after_first_ndf(tmp_path, capsys, fake_render, monkeypatch):
    real = sys.modules["wpt.render.renderer"].render

    def second_interrupted(scene, **kw):
        if scene.ladder.ndf != "ggx":
            raise KeyboardInterrupt
        return real(scene, **kw)

    monkeypatch.setattr(sys.modules["wpt.render.renderer"], "render", second_interrupted)
    rc, out, err = run(["render", "--ndf", "ggx,beckmann", *TINY_ARGS, "--out", str(tmp_path)], capsys)
    assert rc == 130
    assert len(out.splitlines()) == 2 and "nothing written after the 2 file(s) listed above" in err
    assert files_in(tmp_path) == sorted(Path(p).name for p in out.splitlines())


# ------------------------------------------------------------------------------------------
# End to end with the real renderer (tiny sizes)
# ------------------------------------------------------------------------------------------


def test_end_to_end_render(tmp_path, capsys):
    rc, out, err = run(["render", *TINY_ARGS, "--threads", "2", "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    exr = tmp_path / "ladder_ggx_r0.1-0.9x3_gold_vndf_hc_4spp_s0_96x64.exr"
    assert out.splitlines() == [str(exr), str(exr.with_suffix(".png"))]
    img, meta = image_io.read_exr(exr)
    assert img.shape == (64, 96, 3) and img.dtype == np.float32
    assert np.all(np.isfinite(img)) and img.min() >= 0.0 and img.max() > 0.0
    assert meta["wpt:ndf"] == "ggx" and meta["wpt:spp"] == 4 and meta["wpt:seed"] == 0
    assert float(meta["wpt:render_seconds"]) > 0.0
    assert exr.with_suffix(".png").stat().st_size > 0


def test_thread_count_determinism(tiny_ladder):
    from wpt.render.renderer import render

    a = render(tiny_ladder, threads=1).image
    b = render(tiny_ladder, threads=2).image
    assert a.shape == (64, 96, 3) and a.dtype == np.float32
    assert np.array_equal(a.view(np.uint32), b.view(np.uint32))
    c = render(sc.with_render_settings(tiny_ladder, seed=1), threads=2).image
    assert not np.array_equal(a, c)



def test_passes_without_barriers_keep_the_image(tiny_ladder, monkeypatch):
    """Threads take (pass, chunk) jobs without waiting for a pass to end, each chunk's passes in
    order: 24 small chunks and three passes (8, 8, 4 spp) on 2 and 3 threads give the 1-thread
    image bit for bit, in one call or in calls split at a pass boundary; a failing launch is
    raised to the caller, not waited on forever."""
    from wpt.render import renderer as R
    monkeypatch.setattr(R, "CHUNK_PIXELS", 256)
    s = sc.with_render_settings(tiny_ladder, spp=20)
    a = R.render(s, threads=1).image.view(np.uint32)
    for threads in (2, 3):
        assert np.array_equal(R.render(s, threads=threads).image.view(np.uint32), a)
    r = R.Renderer(s, threads=2)
    r.add_samples(0, 8)
    r.add_samples(8, 20)
    assert np.array_equal(r.image().view(np.uint32), a)
    r = R.Renderer(s, threads=2)
    launch, calls = r._launch, []

    def failing(off, cnt, s0, s1):
        calls.append(s0)
        if len(calls) == 30:  # in the second pass
            raise RuntimeError("launch failed")
        launch(off, cnt, s0, s1)

    r._launch = failing
    with pytest.raises(RuntimeError, match="launch failed"):
        r.add_samples(0, 20)
    assert len(calls) < 72

def test_ladder_toml_renders_bit_identically(tiny_ladder):
    from wpt.render.renderer import render

    from_file = sc.with_resolution(
        sc.load_scene(SCENES / "ladder.toml", roughness=TINY_ROUGHNESS, spp=4), 96, 64)
    assert sc.spec_digest(from_file) == sc.spec_digest(tiny_ladder)
    a = render(tiny_ladder, threads=2).image
    b = render(from_file, threads=2).image
    assert np.array_equal(a.view(np.uint32), b.view(np.uint32))


def sphere_luminance(img, camera, center, radius=1.0, shrink=0.7):
    h, w = img.shape[:2]
    cx, cy = project(camera, center)
    rad = projected_radius(camera, center, radius) * shrink
    yy, xx = np.mgrid[0:h, 0:w]
    mask = (xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2 <= rad**2
    lum = img[..., 0] * 0.2126 + img[..., 1] * 0.7152 + img[..., 2] * 0.0722
    return lum[mask]


def test_left_sphere_sharper_than_right():
    from wpt.render.renderer import render

    scene = build_tiny_ladder(spp=16, size=(192, 128))
    img = render(scene, threads=2).image
    centers = sc.sphere_centers(3)
    left = sphere_luminance(img, scene.camera, centers[0])
    right = sphere_luminance(img, scene.camera, centers[2])
    assert left.size > 100 and right.size > 100
    # A smooth sphere mirrors the bright light and the horizon crisply: high contrast across it.
    assert np.var(left) > 2.0 * np.var(right), (np.var(left), np.var(right))


def test_accel_is_passed_and_checked(tmp_path, capsys, fake_render):
    rc, out, err = run(["render", *TINY_ARGS, "--accel", "warp", "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    assert fake_render[-1]["accel"] == "warp"
    rc, out, err = run(["render", *TINY_ARGS, "--accel", "embree", "--out", str(tmp_path / "x")], capsys)
    assert rc == 2 and "embree" in err and "wpt" in err
    assert not (tmp_path / "x").exists()
