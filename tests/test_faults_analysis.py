"""Faults and hostile input of the analysis commands (``wpt curves``, ``stability``, ``converge``,
``compare``, ``heightfield``): sizes beyond their caps or the memory available are one-line errors
before any work, a reference with a NaN pixel is refused, a run that would check nothing is
refused, and Ctrl-C (SIGINT) ends a run with status 130 and no output file, complete or partial.

The memory checks are tested by shrinking what :func:`wpt.limits.available_memory` reports; the
interrupts by a KeyboardInterrupt in the write phase (in process) and by a real SIGINT sent to a
``python -m wpt`` process that is rendering or sweeping.
"""

from __future__ import annotations

import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from wpt import limits
from wpt.cli import main

REPO = Path(__file__).resolve().parents[1]
INTERRUPTED = "wpt: interrupted; nothing written"


def run_cli(argv, capsys):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_line_error(rc, err, *texts):
    assert rc == 2, err
    assert err.startswith("wpt: error: ") and err.count("\n") == 1, err
    for t in texts:
        assert t in err, err


def nothing_in(folder: Path) -> bool:
    """The folder is missing or holds no file at all (hidden temporary files included)."""
    return not folder.exists() or not any(folder.iterdir())


@pytest.fixture
def little_memory(monkeypatch):
    """The machine says it has 64 MiB available."""
    monkeypatch.setattr(limits, "available_memory", lambda: 64 * 2**20)


def write_exr(path: Path, rgb, metadata=None) -> Path:
    from wpt.io import images as image_io

    image_io.write_exr(path, np.asarray(rgb, np.float32), metadata)
    return path


# --- sizes: the caps -----------------------------------------------------------------------------


def test_curves_refuses_samples_over_the_cap(tmp_path, capsys):
    rc, _, err = run_cli(["curves", "--samples", 100_000_000, "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, "samples 100000000 is more than the maximum 1000000")
    assert nothing_in(tmp_path / "o")


def test_stability_refuses_perturbations_over_the_cap(tmp_path, capsys):
    rc, _, err = run_cli(["stability", "--perturbations", 100_000_000, "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, "perturbations 100000000 is more than the maximum 1000000")
    assert nothing_in(tmp_path / "o")


@pytest.mark.parametrize("argv, text", [
    (["--resolution", "65536x65536"], "ladder image of 65536x65536 = 4294967296 pixels is more than the maximum"),
    (["--grazing-resolution", "65536x8192"], "grazing image of 65536x8192"),
    (["--spp", str(2**31)], "spp 2147483648 is more than the maximum 2147483647"),
    (["--threads", "100000"], "threads 100000 is more than the maximum 1024"),
    (["--render-roughness", ",".join(["0.5"] * 600)], "render-roughness values 600 is more than the maximum 512"),
])
def test_stability_refuses_render_sizes_over_the_caps(tmp_path, capsys, argv, text):
    rc, _, err = run_cli(["stability", "--no-sweep", "--out", tmp_path / "o", *argv], capsys)
    assert_one_line_error(rc, err, text)
    assert nothing_in(tmp_path / "o")


@pytest.mark.parametrize("argv, text", [
    (["--spp", f"1:{2**32}"], "B 4294967296 is more than the maximum 2147483647"),
    (["--reference", f"self:{2**32}"], "N 4294967296 is more than the maximum 2147483647"),
    (["--threads", "100000"], "threads 100000 is more than the maximum 1024"),
    (["--resolution", "65536x65536"], "image of 65536x65536 = 4294967296 pixels is more than the maximum"),
    (["--roughness", "0:1:1000"], "1000 is more than the maximum 512"),
])
def test_converge_refuses_sizes_over_the_caps(tmp_path, capsys, argv, text):
    rc, _, err = run_cli(["converge", "--out", tmp_path / "o", *argv], capsys)
    assert_one_line_error(rc, err, text)
    assert nothing_in(tmp_path / "o")


def test_compare_refuses_a_ladder_over_the_cap(tmp_path, capsys):
    a = write_exr(tmp_path / "a.exr", np.ones((8, 16, 3)))
    rc, _, err = run_cli(["compare", a, a, "--ladder", "0:1:1000000", "--json", tmp_path / "c.json"], capsys)
    assert_one_line_error(rc, err, "1000000 is more than the maximum 512")
    assert not (tmp_path / "c.json").exists()


def test_compare_refuses_ladder_metadata_over_the_cap(tmp_path, capsys):
    meta = {"wpt:roughness": ",".join(["0.5"] * 600), "wpt:rows": "metal"}
    a = write_exr(tmp_path / "a.exr", np.ones((8, 16, 3)), meta)
    b = write_exr(tmp_path / "b.exr", np.ones((8, 16, 3)))
    rc, _, err = run_cli(["compare", a, b], capsys)
    assert_one_line_error(rc, err, f"{a}: the ladder metadata lists 600 rungs, more than the maximum 512")


# --- sizes: the memory ---------------------------------------------------------------------------


def test_curves_refuses_a_run_bigger_than_the_memory(tmp_path, capsys, little_memory):
    rc, _, err = run_cli(["curves", "--samples", 1_000_000, "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, "1000000 samples of 5 curve(s) needs about", "GiB available")
    assert nothing_in(tmp_path / "o")


def test_heightfield_refuses_a_grid_bigger_than_the_memory(tmp_path, capsys, little_memory):
    rc, _, err = run_cli(["heightfield", "--size", 4096, "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, "a heightfield of 4096x4096 needs about 1.5 GiB of memory")
    assert nothing_in(tmp_path / "o")


def test_converge_refuses_a_study_bigger_than_the_memory(tmp_path, capsys, little_memory):
    # the default furnace study: 4 samplers x 9 spheres, each rendered alone over 1152 x 256 pixels
    rc, _, err = run_cli(["converge", "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, "a study of 4 run(s) at 1152x256 needs about")
    assert nothing_in(tmp_path / "o")


def test_converge_memory_estimate_counts_a_renderer_per_sampler_and_furnace_sphere():
    from wpt.analysis import converge as cv

    runs = [("ggx", s) for s in ("vndf", "dcos", "cosine", "uniform")] + [("phong", "dcos")]
    furnace = cv.study_bytes(runs, 9, 1, 1152, 256, "furnace")
    exr = cv.study_bytes(runs, 9, 1, 1152, 256, "exr")
    per_renderer = 1152 * 256 * limits.PROGRESSIVE_BYTES_PER_PIXEL
    assert furnace > 36 * per_renderer and exr < 5 * per_renderer + 1152 * 256 * 300 + 36 * 2**20


def test_stability_refuses_renders_bigger_than_the_memory(tmp_path, capsys, little_memory):
    rc, _, err = run_cli(["stability", "--no-sweep", "--resolution", "1024x1024", "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, "ladder image of 1024x1024 needs about")
    assert nothing_in(tmp_path / "o")


def test_compare_refuses_images_bigger_than_the_memory(tmp_path, capsys, monkeypatch):
    a = write_exr(tmp_path / "a.exr", np.ones((256, 512, 3)))
    # room to read each image (3 MiB; checked by the reader) but not for the comparison
    monkeypatch.setattr(limits, "available_memory", lambda: 8 * 2**20)
    rc, _, err = run_cli(["compare", a, a, "--ladder", "0.1:0.9", "--json", tmp_path / "c.json"], capsys)
    assert_one_line_error(rc, err, "comparing 512x256 images in 11 regions needs about")
    assert not (tmp_path / "c.json").exists()


def test_stability_sweep_memory_does_not_grow_with_the_perturbations():
    """compare() evaluates the perturbed copies PERTURBATION_CHUNK at a time; the structured
    copies (every component up, down, and mixed) come once, at the start of each sign's run."""
    from wpt.analysis import stability as st

    x = st.f32(np.array([[0.6, 0.0, 0.8], [0.0, 0.6, 0.8]]))
    rows = []

    def call(precision, alpha, arr):
        rows.append(len(arr))
        return {"v": arr[:, 0] + arr[:, 2]}

    rng = np.random.default_rng(0)
    st.compare(call, [x], ["d"], 0.5, {"v": "rel"}, rng, k=100)
    assert rows[:2] == [2, 2] and max(rows[2:]) == 2 * st.PERTURBATION_CHUNK
    assert sum(rows[2:]) == 2 * 50 * 2  # 50 copies per sign of 2 inputs
    # copy 0 moves every component up, copy 1 down (then random signs)
    first = st._perturb([x], ["d"], 3, np.random.default_rng(1))[0].reshape(3, 2, 3)
    later = st._perturb([x], ["d"], 3, np.random.default_rng(1), start=8)[0].reshape(3, 2, 3)
    assert np.all(first[0] >= x) and np.all(first[1] <= x)
    assert not np.array_equal(later[:2], first[:2])


# --- inputs that would give a meaningless report -------------------------------------------------


def test_converge_refuses_a_reference_with_a_nan_pixel(tmp_path, capsys):
    img = np.ones((256, 128, 3))
    img[3, 5, 1] = np.nan
    ref = write_exr(tmp_path / "ref.exr", img)
    rc, _, err = run_cli(["converge", "--roughness", "0.5", "--reference", ref, "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, f"reference '{ref}': 1 pixel is NaN or infinite")
    assert nothing_in(tmp_path / "o")


def test_stability_refuses_to_check_nothing(tmp_path, capsys):
    rc, out, err = run_cli(["stability", "--no-sweep", "--no-render", "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, "--no-sweep and --no-render together check nothing")
    assert "NaN/Inf" not in out and nothing_in(tmp_path / "o")


# --- Ctrl-C in the write phase: nothing appears ---------------------------------------------------


def _interrupt(*args, **kwargs):
    raise KeyboardInterrupt


def test_stability_interrupted_while_writing_leaves_nothing(tmp_path, capsys, monkeypatch):
    from wpt.analysis import stability as st

    monkeypatch.setattr(st, "render_checks", lambda *a, **k: {"ladder": [], "grazing": [], "jump": []})
    write_text = Path.write_text

    def interrupted_on_md(self, *args, **kwargs):  # stability.md: after stability.json, today
        if ".md" in self.name:
            raise KeyboardInterrupt
        return write_text(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", interrupted_on_md)
    rc, _, err = run_cli(["stability", "--no-sweep", "--ndf", "ggx", "--out", tmp_path], capsys)
    assert rc == 130 and INTERRUPTED in err
    assert nothing_in(tmp_path)


def test_curves_interrupted_while_writing_leaves_nothing(tmp_path, capsys, monkeypatch):
    from wpt.analysis import figures

    theta = np.linspace(-90.0, 90.0, 5)
    monkeypatch.setattr(figures, "ndf_curves", lambda *a, **k: {"theta_deg": theta, "ggx": np.cos(theta)})
    monkeypatch.setattr(figures, "plot_curves", _interrupt)  # after the CSV, today
    rc, out, err = run_cli(["curves", "--ndf", "ggx", "--out", tmp_path], capsys)
    assert rc == 130 and INTERRUPTED in err and ".csv" not in out
    assert nothing_in(tmp_path)


def test_heightfield_interrupted_while_writing_leaves_nothing(tmp_path, capsys, monkeypatch):
    from wpt.analysis import figures

    monkeypatch.setattr(figures, "plot_heightfield", _interrupt)  # after the CSV, today
    rc, _, err = run_cli(["heightfield", "--size", 16, "--correlation", 0, "--bins", 9, "--out", tmp_path], capsys)
    assert rc == 130 and INTERRUPTED in err
    assert nothing_in(tmp_path)


def test_compare_interrupted_while_writing_leaves_nothing(tmp_path, capsys, monkeypatch):
    import wpt.cli.compare as cli_compare

    a = write_exr(tmp_path / "a.exr", np.ones((8, 16, 3)))
    b = write_exr(tmp_path / "b.exr", np.full((8, 16, 3), 1.1))
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.setattr(cli_compare, "_json_definitions", _interrupt)  # after the heatmap, today
    rc, _, err = run_cli(["compare", a, b, "--heatmap", out / "h.png", "--json", out / "c.json"], capsys)
    assert rc == 130 and INTERRUPTED in err
    assert nothing_in(out)


# --- a real SIGINT ---------------------------------------------------------------------------------


def _start(argv, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "wpt", *map(str, argv)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_line(proc: subprocess.Popen, text: str, timeout: float) -> list[str]:
    """The stderr lines up to the first that contains ``text`` (fails after ``timeout`` s)."""
    lines: list[str] = []
    sel = selectors.DefaultSelector()
    sel.register(proc.stderr, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if not sel.select(timeout=0.2):
                continue
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
            if text in line:
                return lines
    finally:
        sel.close()
    proc.kill()
    proc.communicate()
    pytest.fail(f"no line with {text!r} within {timeout} s: {''.join(lines)}")


def _interrupt_and_wait(proc: subprocess.Popen, within: float) -> tuple[int, str, float]:
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=within)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"still running {within} s after SIGINT")
    return proc.returncode, err, time.monotonic() - t0


def test_sigint_stops_converge_and_writes_nothing(tmp_path):
    """Renders progressively to 2^20 spp (minutes); SIGINT after the first step, once the
    self:4 reference is rendered (whose cache file was written at once, today)."""
    out = tmp_path / "out"
    proc = _start(["converge", "--roughness", "0.5", "--sampler", "vndf", "--spp", f"1:{2**20}",
                   "--reference", "self:4", "--resolution", "64x64", "--out", out], tmp_path)
    lines = _wait_for_line(proc, "ggx: 2 spp", timeout=90)
    assert any("reference: rendering 4 spp" in line for line in lines)
    rc, err, seconds = _interrupt_and_wait(proc, within=10)
    assert rc == 130 and INTERRUPTED in err, err
    assert seconds < 5, seconds
    assert nothing_in(out), sorted(p.name for p in out.iterdir())


def test_sigint_stops_the_stability_sweep_and_writes_nothing(tmp_path):
    """A warm-up run loads the sweep's kernels (compiling them if the cache lacks them); then a
    sweep of 10^6 perturbations per input (hours) is interrupted after 3 s of work."""
    sweep = ["stability", "--no-render", "--ndf", "ggx", "--sampler", "vndf", "--masking", "height-correlated",
             "--kind", "conductor", "--grid", "reduced"]
    warm = subprocess.run([sys.executable, "-m", "wpt", *sweep, "--out", str(tmp_path / "warm")], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300, check=False)
    assert warm.returncode == 0, warm.stderr
    out = tmp_path / "out"
    proc = _start([*sweep, "--perturbations", 1_000_000, "--out", out], tmp_path)
    time.sleep(3.0)
    assert proc.poll() is None, proc.communicate()
    rc, err, seconds = _interrupt_and_wait(proc, within=10)
    assert rc == 130 and INTERRUPTED in err, err
    assert seconds < 3, seconds
    assert nothing_in(out)
