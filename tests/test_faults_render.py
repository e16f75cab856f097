"""Faults around ``wpt render``: full disks, Ctrl-C, closed pipes, long names, sizes, stale files.

The full-disk tests mount a small tmpfs (root only; skipped with the reason otherwise). The
signal and pipe tests run ``python -m wpt`` in a subprocess; its kernel is the one the other
render tests compile, so Warp's kernel cache makes them quick after the first.
"""

from __future__ import annotations

import errno
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wpt import cli, limits
from wpt.errors import WptError
from wpt.io import atomic, images
from wpt.render.renderer import PASS_SPP, pass_count, passes

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--resolution", "64x32", "--spp", "1"]


def wpt(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wpt", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, **kw)


def one_error_line(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("wpt: error: "), err
    for w in words:
        assert w in lines[0], err


# ------------------------------------------------------------------------------------------
# A full disk: nothing under a final name, no probe left, exit 2
# ------------------------------------------------------------------------------------------


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 256 KiB tmpfs, unmounted afterwards; skipped where it cannot be mounted."""
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root and mount(8)")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def fill(mnt: Path, free_kib: int) -> None:
    """Leave about ``free_kib`` KiB free on the tmpfs."""
    fill_file = mnt / "fill"
    fill_file.unlink(missing_ok=True)
    free = shutil.disk_usage(mnt).free
    with open(fill_file, "wb") as f:
        f.write(b"\0" * max(free - free_kib * 1024, 0))


@pytest.mark.parametrize("free_kib", [0, 8, 12])
def test_full_disk_writes_nothing_and_exits_2(small_tmpfs, free_kib):
    # 8 KiB free used to give a cut-off EXR and a 0-byte PNG under their final names and exit 0;
    # 12 KiB a good EXR and a 0-byte PNG. The EXR (about 8.7 KB) and PNG (about 3 KB) appear together.
    out = small_tmpfs / "out"
    out.mkdir()
    fill(small_tmpfs, free_kib)
    r = wpt("render", *SMALL, "--out", str(out))
    assert r.returncode == 2, r.stderr
    one_error_line(r.stderr, "No space left on device")
    assert os.listdir(out) == []  # no final name, no temporary file, no probe


def test_enough_disk_writes_both(small_tmpfs):
    out = small_tmpfs / "out"
    fill(small_tmpfs, 64)
    r = wpt("render", *SMALL, "--out", str(out))
    assert r.returncode == 0, r.stderr
    names = sorted(os.listdir(out))
    assert [Path(n).suffix for n in names] == [".exr", ".png"]
    pixels, _ = images.read_exr(out / names[0])
    assert pixels.shape == (32, 64, 3)


# ------------------------------------------------------------------------------------------
# Atomic writes (any machine)
# ------------------------------------------------------------------------------------------


def test_a_failed_verification_leaves_nothing(tmp_path):
    target = tmp_path / "a.txt"
    with pytest.raises(WptError, match="incomplete"):
        atomic.write_atomic(target, lambda tmp: tmp.write_text("half"), verify=lambda tmp: False)
    assert os.listdir(tmp_path) == []


def test_enospc_is_reported_as_no_space(tmp_path):
    def writer(tmp):
        tmp.write_bytes(b"x")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(WptError, match="No space left on device"):
        atomic.write_atomic(tmp_path / "a.exr", writer)
    assert os.listdir(tmp_path) == []


def test_together_writes_all_or_none(tmp_path):
    with pytest.raises(WptError):
        with atomic.together():
            atomic.write_atomic(tmp_path / "a.txt", lambda tmp: tmp.write_text("a"))
            atomic.write_atomic(tmp_path / "b.txt", lambda tmp: tmp.write_text("b"), verify=lambda tmp: False)
    assert os.listdir(tmp_path) == []
    with pytest.raises(KeyboardInterrupt):
        with atomic.together():
            atomic.write_atomic(tmp_path / "a.txt", lambda tmp: tmp.write_text("a"))
            raise KeyboardInterrupt
    assert os.listdir(tmp_path) == []
    with atomic.together():
        atomic.write_atomic(tmp_path / "a.txt", lambda tmp: tmp.write_text("a"))
        assert not (tmp_path / "a.txt").exists()  # renamed when the block ends
    assert os.listdir(tmp_path) == ["a.txt"]


def test_stale_temporaries_are_removed_by_the_next_run(tmp_path):
    old = time.time() - 2 * atomic.STALE_TMP_S
    stale = [tmp_path / ".ladder_ggx.4242-0123abcd.tmp.exr", tmp_path / ".wpt-probe-4242"]
    fresh = tmp_path / ".ladder_ggx.4243-89abcdef.tmp.png"
    user = tmp_path / ".notes.tmp"  # not a name wpt writes: kept whatever its age
    for p in (*stale, fresh, user):
        p.write_bytes(b"x")
    for p in (*stale, user):
        os.utime(p, (old, old))
    cli.check_out_dir(tmp_path)
    assert sorted(os.listdir(tmp_path)) == sorted([fresh.name, user.name])


# ------------------------------------------------------------------------------------------
# Ctrl-C stops a multi-threaded render
# ------------------------------------------------------------------------------------------


def test_ctrl_c_stops_a_multithreaded_render(tmp_path):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "wpt", "render", "--spp", "1000000", "--threads", "2",
                          "--resolution", "256x128", "--progress", "--out", str(out)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        seen = b""
        deadline = time.monotonic() + 240  # a cold kernel cache compiles first
        while b"%" not in seen and time.monotonic() < deadline and p.poll() is None:
            if select.select([p.stderr], [], [], 1.0)[0]:
                seen += os.read(p.stderr.fileno(), 4096)
        assert b"%" in seen, seen  # the progress bar: the workers are rendering
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        rc = p.wait(timeout=10)
        stopped = time.monotonic() - t0
    finally:
        p.kill()
        p.wait()
    rest = p.stderr.read().decode()
    assert rc == 130, rest
    assert stopped < 3.0  # the workers stop after their current chunk (about 0.1 s)
    assert "interrupted; nothing written" in rest
    assert os.listdir(out) == []


def test_passes_are_generated_lazily():
    # --spp 99999999999999999 used to build the pass list before the first sample
    gen = passes(0, limits.MAX_SPP)
    assert next(gen) == (0, PASS_SPP) and next(gen) == (PASS_SPP, 2 * PASS_SPP)
    assert pass_count(0, limits.MAX_SPP) == -(-limits.MAX_SPP // PASS_SPP)
    for a, b in [(0, 64), (3, 20), (8, 16), (5, 5), (7, 9), (0, 1)]:
        got = list(passes(a, b))
        assert len(got) == pass_count(a, b)
        cuts = sorted({a, b, *range(PASS_SPP * (a // PASS_SPP + 1), b, PASS_SPP)})  # the old list
        assert got == ([] if a == b else list(zip(cuts[:-1], cuts[1:])))


# ------------------------------------------------------------------------------------------
# Standard output: a closed pipe, a full device
# ------------------------------------------------------------------------------------------


def test_a_closed_pipe_finishes_the_work_quietly(tmp_path):
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "wpt", "render", "--ndf", "ggx,beckmann", "--resolution", "32x16",
                          "--spp", "1", "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.readline()  # `| head -n 1`
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=300) == 0
    assert err == ""
    assert len([n for n in os.listdir(out) if n.endswith(".exr")]) == 3  # two images and the sheet


def test_dev_full_is_one_line(tmp_path):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    out = tmp_path / "out"
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "wpt", "render", "--resolution", "32x16", "--spp", "1", "--out",
                            str(out)], cwd=ROOT, stdout=full, stderr=subprocess.PIPE, text=True, timeout=300)
    assert r.returncode == 2
    one_error_line(r.stderr, "standard output", "No space left on device")
    assert len(os.listdir(out)) == 2  # the images are written all the same


# ------------------------------------------------------------------------------------------
# Checked before any work: names, sizes, argparse errors
# ------------------------------------------------------------------------------------------


def run_main(argv, capsys):
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_an_output_name_too_long_is_refused_before_rendering(tmp_path, capsys):
    scene = tmp_path / (("r" * 215) + ".toml")
    scene.write_bytes((ROOT / "scenes" / "furnace.toml").read_bytes())
    rc, _, err = run_main(["render", "--scene", str(scene), "--out", str(tmp_path / "out"), *SMALL], capsys)
    assert rc == 2
    one_error_line(err, "too long", "limit is 255")
    assert os.listdir(tmp_path / "out") == []


def test_sizes_checked_against_caps_and_memory(tmp_path, capsys, monkeypatch):
    rc, _, err = run_main(["render", "--resolution", "65536x65536", "--out", str(tmp_path)], capsys)
    assert rc == 2
    one_error_line(err, "65536x65536", str(limits.MAX_PIXELS))
    monkeypatch.setattr(limits, "available_memory", lambda: 2**30)
    rc, _, err = run_main(["render", "--resolution", "4096x4096", "--out", str(tmp_path)], capsys)
    assert rc == 2
    one_error_line(err, "4096x4096", "needs about 2.5 GiB", "1.0 GiB available")
    assert os.listdir(tmp_path) == []


def test_huge_spp_under_a_memory_limit_is_one_line():
    # used to build a pass list until the system killed it at 24 GB
    r = subprocess.run(["bash", "-c", f"ulimit -v 2000000; exec {sys.executable} -m wpt render "
                                      "--spp 99999999999999999999 --out /nonexistent-wpt-out"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    one_error_line(r.stderr, "99999999999999999999")


def test_argparse_type_errors_are_one_line(capsys):
    rc, _, err = run_main(["render", "--spp", "many"], capsys)
    assert rc == 2
    one_error_line(err, "--spp", "'many'", "wpt render --help")
    rc, _, err = run_main(["render", "--no-such-flag"], capsys)
    assert rc == 2
    one_error_line(err, "--no-such-flag")


def test_scene_files_with_the_same_stem_keep_their_own_outputs(tmp_path, capsys):
    text = (ROOT / "scenes" / "furnace.toml").read_text()
    for folder, extra in (("a", ""), ("b", "\n# another room\n")):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "furnace.toml").write_text(text + extra)
    out = tmp_path / "out"
    for folder in ("a", "b", "a"):  # "a" twice: the same file keeps its names
        rc, _, err = run_main(["render", "--scene", str(tmp_path / folder / "furnace.toml"), *SMALL,
                               "--out", str(out)], capsys)
        assert rc == 0, err
    names = sorted(os.listdir(out))
    assert len(names) == 4 and all(n.startswith("furnace-") for n in names)


def test_thread_count_is_capped(tmp_path, capsys):
    rc, _, err = run_main(["render", "--threads", "100000", "--out", str(tmp_path)], capsys)
    assert rc == 2
    one_error_line(err, "100000", str(limits.MAX_THREADS))


def test_an_image_too_large_is_refused_before_it_is_read(tmp_path, monkeypatch):
    import numpy as np

    path = tmp_path / "a.exr"
    images.write_exr(path, np.zeros((40, 50, 3), np.float32))
    monkeypatch.setattr(limits, "MAX_PIXELS", 1000)
    for read in (images.read_exr, images.read_rgb):
        with pytest.raises(WptError, match=r"a\.exr: image of 50x40 = 2000 pixels is more than the maximum 1000"):
            read(path)
    monkeypatch.setattr(limits, "available_memory", lambda: 4096)
    monkeypatch.setattr(limits, "MAX_PIXELS", 2**28)
    with pytest.raises(WptError, match=r"a\.exr: reading 50x40 needs about"):
        images.read_rgb(path)
