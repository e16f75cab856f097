"""The documentation stays in step with the code: README.md's quick start is what CI runs, every
flag of every subcommand and every scene-file key is documented in docs/reference.md, the reports
hold their commands, tables and figures, README.md stays a short guide, and no document cites a
file outside the repository."""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import subprocess
from pathlib import Path

import pytest

from wpt.cli import build_parser
from wpt.names import NDFS

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FIGURES = DOCS / "figures"


def read(name: str) -> str:
    return (ROOT / name).read_text(encoding="utf-8")


def section(text: str, heading: str) -> str:
    """The part of ``text`` from the level-2 ``heading`` to the next level-2 heading."""
    assert f"\n{heading}\n" in f"\n{text}", f"no section {heading!r}"
    return f"\n{text}".split(f"\n{heading}\n", 1)[1].split("\n## ", 1)[0]


def subcommand(name: str) -> argparse.ArgumentParser:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def long_flags(name: str) -> list[str]:
    return [flag for action in subcommand(name)._actions for flag in action.option_strings
            if flag.startswith("--") and flag != "--help"]


def reference_section(name: str) -> str:
    return section(read("docs/reference.md"), f"## `wpt {name}`")


def documents() -> list[Path]:
    """README.md and the Markdown files under docs/ (the tracked ones where git can tell)."""
    try:
        out = subprocess.run(["git", "ls-files", "README.md", "docs"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()
        tracked = [ROOT / p for p in out if p.endswith(".md")]
    except (OSError, subprocess.CalledProcessError):
        tracked = []
    found = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
    return sorted(set(tracked) | set(found))


# ------------------------------------------------------------------------------------------
# README.md: the quick start and its size
# ------------------------------------------------------------------------------------------


def readme_quick_start() -> list[str]:
    block = section(read("README.md"), "## Quick start").split("```sh\n", 1)[1].split("```", 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def test_readme_quick_start_is_two_commands_and_ci_runs_the_second():
    first, second = readme_quick_start()
    assert first == "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/wpt render"
    assert second == "python3 -m venv .venv && .venv/bin/pip install -e '.[test]' && .venv/bin/python -m pytest -q"
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert ci[0] == "#!/usr/bin/env bash" and "set -euo pipefail" in ci
    assert second in ci
    assert os.access(ROOT / ".ci" / "run", os.X_OK)


def test_readme_is_a_short_guide():
    text = read("README.md")
    assert len(text.splitlines()) <= 300
    for heading in ("## Python API", "## Adding an NDF", "## Adding a material kind", "## Layout of the package",
                    "## Testing"):
        assert f"\n{heading}\n" in text, heading
    for name in ("render", "compare", "converge", "curves", "heightfield", "stability"):
        assert f"`wpt {name}" in text, name
    for page in ("reference", "model", "comparing", "convergence", "stability", "figures", "performance"):
        assert f"(docs/{page}.md" in text, page
    picture = re.search(r"!\[[^\]]*\]\((docs/figures/[^)]+\.png)\)", text)
    assert picture and (ROOT / picture.group(1)).is_file()


# ------------------------------------------------------------------------------------------
# docs/reference.md: every flag, every scene key
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["render", "compare", "converge", "curves", "heightfield", "stability"])
def test_reference_documents_every_flag(name):
    text = reference_section(name)
    for flag in long_flags(name):
        assert f"| `{flag}" in text, (name, flag)


def test_every_converge_flag_has_help_ending_in_a_period():
    for action in subcommand("converge")._actions:
        if action.option_strings and action.dest != "help":
            assert action.help and action.help.endswith("."), action.option_strings


def _scene_keys(name: str):
    """A key table of the scene loader, wherever in the ``wpt.scene`` package it lives."""
    import wpt.scene

    if hasattr(wpt.scene, name):
        return getattr(wpt.scene, name)
    for info in pkgutil.iter_modules(wpt.scene.__path__, "wpt.scene."):
        mod = importlib.import_module(info.name)
        if hasattr(mod, name):
            return getattr(mod, name)
    raise AssertionError(f"no {name} in wpt.scene")


def test_reference_documents_every_scene_key():
    text = section(read("docs/reference.md"), "## Scene files")
    keys = [f"camera.{k}" for k in _scene_keys("_CAMERA_KEYS")] + [f"render.{k}" for k in _scene_keys("_RENDER_KEYS")]
    keys += [f"environment.{k}" for k in _scene_keys("_ENV_KEYS")] + [f"ladder.{k}" for k in _scene_keys("_LADDER_KEYS")]
    keys += [f"materials.NAME.{k}" for k in _scene_keys("_MATERIAL_KEYS")]
    keys += [f"lights.{k}" for t in _scene_keys("_LIGHT_KEYS").values() for k in t]
    keys += [f"objects.{k}" for t in _scene_keys("_OBJECT_KEYS").values() for k in t]
    for key in keys:
        assert f"| `{key}` |" in text, key


# ------------------------------------------------------------------------------------------
# The reports: commands, tables and figures
# ------------------------------------------------------------------------------------------


def figure_is_small(name: str) -> bool:
    path = FIGURES / f"{name}.png"
    return path.is_file() and path.stat().st_size < 300_000


def test_comparing_holds_the_noise_assumption_and_the_mitsuba_setup():
    text = read("docs/comparing.md")
    assert "independent" in text and "mi.load_dict" in text and "fov_axis" in text


def test_convergence_holds_the_command_and_its_figure():
    text = read("docs/convergence.md")
    assert "wpt converge --ndf ggx,beckmann --resolution 576x128 --spp 1:256" in text
    figure = "converge_ggx+beckmann_r0.1-0.9x9_hc_furnace_1-256spp_s0_576x128"
    assert f"(figures/{figure}.png)" in text and figure_is_small(figure)


def test_figures_hold_the_sheet_metadata_and_the_pictures():
    text = read("docs/figures.md")
    assert "wpt:rows_ndf" in text
    for png in ("curves_all_r0.5_unnormalized", "heightfield_gaussian_r0.5_c4_n512_s0",
                "heightfield_uniform_r0.5_c0_n512_s0", "sheet_ladder_all_r0.0-1.0x6_gold_dcos+vndf_hc_64spp_s0_384x96"):
        assert f"(figures/{png}.png)" in text and figure_is_small(png), png


def test_stability_holds_its_table_and_the_guards():
    text = read("docs/stability.md")
    for name in NDFS:
        assert f"| {name} |" in text, name
    assert "GUARD_CASES" in text and "# guard:" in text


# ------------------------------------------------------------------------------------------
# Links and citations
# ------------------------------------------------------------------------------------------


def test_no_document_cites_a_file_outside_the_repository():
    """Neither the documents nor the code and scene files cite files outside the repository (the
    words are split here so that this file does not cite them either)."""
    words = ("microfacet_" + "reference", "../" + "shared")
    code = [*ROOT.glob("wpt/**/*.py"), *ROOT.glob("tests/*.py"), *ROOT.glob("benchmarks/*.py"), *ROOT.glob("scenes/*")]
    for path in [*documents(), *code]:
        text = path.read_text(encoding="utf-8")
        for word in words:
            assert word not in text, (path.name, word)


LINK = re.compile(r"\]\(([^)\s]+)\)")


def anchors(path: Path) -> set[str]:
    """GitHub's anchors of a Markdown file's headings: lower case, punctuation dropped, spaces as
    hyphens."""
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    heads = re.findall(r"^#+ (.+)$", text, flags=re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


def test_relative_links_resolve_inside_the_repository():
    for path in documents():
        for target in LINK.findall(path.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", target):
                continue
            name, _, anchor = target.partition("#")
            file = (path.parent / name).resolve() if name else path
            assert file.is_relative_to(ROOT) and file.exists(), (path.name, target)
            if anchor and file.suffix == ".md":
                assert anchor in anchors(file), (path.name, target)


def test_reliability_names_only_tests_that_exist():
    """Each test docs/reliability.md names (``test_{a,b}_x`` stands for ``test_a_x`` and ``test_b_x``)
    is defined in one of the tests/test_faults_*.py files."""
    defined = set()
    for path in (ROOT / "tests").glob("test_faults_*.py"):
        defined |= set(re.findall(r"^def (test_\w+)", path.read_text(encoding="utf-8"), re.M))
    named = set()
    for name in re.findall(r"`(test_[\w{},]+)`", read("docs/reliability.md")):
        m = re.fullmatch(r"(\w*)\{([\w,]+)\}(\w*)", name)
        named |= {f"{m[1]}{alt}{m[3]}" for alt in m[2].split(",")} if m else {name}
    assert len(named) > 40
    assert sorted(named - defined) == []


def test_energy_holds_the_command_its_table_and_figure():
    text = read("docs/energy.md")
    assert "wpt albedo --masking height-correlated" in text and "| ggx | separable | 0.8795 |" in text
    assert "(figures/albedo_all_hc.png)" in text and figure_is_small("albedo_all_hc")


def test_energy_describes_every_multiscatter_mode_and_names_real_tests():
    import re

    from wpt import names

    text = read("docs/energy.md")
    for mode in names.MULTISCATTER:
        assert f"| `{mode}` |" in text, mode
    assert "python benchmarks/multiscatter_truth.py" in text
    assert (ROOT / "benchmarks" / "multiscatter_truth.py").is_file()
    sources = "".join(p.read_text() for p in (ROOT / "tests").glob("test_*.py"))
    for name in re.findall(r"`(test_[a-z0-9_]+)`", text):
        assert f"def {name}(" in sources, name
    sheet = re.search(r"\(figures/(sheet_[^)]*_ms-all_[^)]*)\.png\)", text)
    assert sheet and figure_is_small(sheet.group(1)), "the contact sheet of the four modes"


def test_model_shows_the_roughness_anisotropy_grid():
    text = read("docs/model.md")
    grid = re.search(r"\(figures/(ladder_ggx_[^)]*_a0\.0-0\.9x4_[^)]*)\.png\)", text)
    assert grid and figure_is_small(grid.group(1))
    assert "--anisotropy 0:0.9:4" in text
