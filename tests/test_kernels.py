"""The path-tracing kernel holds only what its scene uses (checked on the generated C++), builds
for CUDA, and renders the CPU's image on a GPU and with either ray caster."""

import dataclasses

import numpy as np
import pytest
from conftest import TINY_ROUGHNESS, build_tiny_ladder

from wpt import scene as S
from wpt.render.kernel import generated_source
from wpt.render.renderer import get_kernel, scene_config

# Source lines that only a given NDF / feature puts into the generated code (Warp copies each
# Python statement into the C++ as a comment).
MARKERS = {
    "beckmann": "_visible_cdf(x, g, k)",  # Beckmann visible-normal inversion
    "phong": "log1p_(-s2)",  # Blinn-Phong D
    "gaussian": "tab[row, tables.TAB_K]",  # Gaussian normalization
    "trowbridge_reitz": "e = (a * a - one) * c2 + one",  # the ellipsoid form
    "ggx": "e = a * a + tan2",  # Walter's tan form
    "area": "lights.cdf[mid]",  # area-light sampling
    "plastic": "coat_probability(wo, par, m, tab)",
}


def _source(scene):
    return generated_source(get_kernel(scene_config(scene)))


@pytest.fixture(scope="module")
def ggx_ladder():
    return S.default_ladder("ggx", (0.1, 0.5, 0.9), spp=1)


def test_ggx_ladder_compiles_only_ggx(ggx_ladder):
    src = _source(ggx_ladder)
    assert MARKERS["ggx"] in src and MARKERS["area"] in src
    for name in ("beckmann", "phong", "gaussian", "trowbridge_reitz", "plastic"):
        assert MARKERS[name] not in src, f"{name} code found in a GGX-only kernel"


def test_no_area_light_code_without_area_light(ggx_ladder):
    scene = dataclasses.replace(ggx_ladder, area_lights=())
    src = _source(scene)
    assert MARKERS["area"] not in src
    assert MARKERS["ggx"] in src


def test_beckmann_ladder_has_beckmann_not_ggx():
    src = _source(S.default_ladder("beckmann", (0.1, 0.9), spp=1))
    assert MARKERS["beckmann"] in src
    for name in ("ggx", "phong", "gaussian", "trowbridge_reitz"):
        assert MARKERS[name] not in src


def test_generated_source_without_warps_private_builder_reads_the_kernel_cache(ggx_ladder):
    """generated_source's fallback (Warp without its private ModuleBuilder) finds the same
    specialized code in the C++ file of Warp's kernel cache."""
    from wpt.render.kernel import _cached_source

    src = _cached_source(get_kernel(scene_config(ggx_ladder)).module)
    assert MARKERS["ggx"] in src and MARKERS["beckmann"] not in src


def test_configs_get_distinct_kernels():
    a = get_kernel(scene_config(S.default_ladder("ggx", (0.5,), spp=1)))
    b = get_kernel(scene_config(S.default_ladder("phong", (0.5,), spp=1)))
    assert a is not b
    assert a.module.name != b.module.name or generated_source(a) != generated_source(b)


def _nvrtc_available():
    import warp as wp

    from wpt import _warp

    _warp.init()
    # Warp says whether it has NVRTC only through its private runtime; without it, skip
    rt = getattr(getattr(getattr(wp, "_src", None), "context", None), "runtime", None)
    return getattr(rt, "toolkit_version", None) is not None


@pytest.mark.skipif(not _nvrtc_available(), reason="Warp has no CUDA compiler (NVRTC) here")
@pytest.mark.parametrize("own_accel", [True, False])
def test_path_kernel_compiles_for_cuda(tmp_path, ggx_ladder, own_accel):
    """The kernel builds for a GPU (PTX for sm_90 through Warp's NVRTC, no device needed) with
    either ray caster: wpt's traversal and packets are CUDA code too, not only CPU code. (It is
    not run: no GPU is lent to this project's tests.)"""
    import warp as wp

    k = get_kernel(scene_config(ggx_ladder), own_accel)
    paths = wp.compile_aot_module(k.module, arch=90, module_dir=tmp_path, use_ptx=True)
    assert paths and all(p.stat().st_size > 0 for p in paths)


def _cuda_device_count():
    import warp as wp

    from wpt import _warp

    _warp.init()
    return wp.get_cuda_device_count()


NO_CUDA = pytest.mark.skipif(_cuda_device_count() == 0, reason="no CUDA device here")


def _render(scene, device, accel):
    from wpt.render.renderer import Renderer

    r = Renderer(scene, threads=2, device=device, accel=accel)
    r.add_samples(0, scene.spp)
    return r


def _z_by_region(ref, cand, scene):
    """z of the candidate's mean difference from the reference in each region of the tiny ladder
    (its rungs, the ground, the sky: :func:`wpt.analysis.compare.rung_stats`), with the standard error
    from both renders' per-pixel variance (the channels' mean variance bounds that of their
    mean). The two renders share their random streams, so their difference is smaller than two
    independent renders'; |z| <= 5 over five regions keeps a false alarm below 1e-5 even for
    independent ones. A region without variance (the sky) gives z = 0 only if it agrees."""
    from wpt.analysis import compare as cmp
    var = (ref.variance().mean(axis=2) + cand.variance().mean(axis=2)) / scene.spp
    masks = {r.name: r.mask for r in cmp.ladder_regions(scene.camera, cmp.LadderLayout(TINY_ROUGHNESS))}
    return {k: st.z for k, st in cmp.rung_stats(cand.image(), ref.image(), masks, var).items()}


@pytest.fixture(scope="module")
def cpu_ladder_render():
    sc = build_tiny_ladder(spp=16)
    return sc, _render(sc, "cpu", "wpt")


@pytest.mark.parametrize("device, accel", [
    ("cpu", "warp"),
    pytest.param("cuda", "warp", marks=NO_CUDA),
    pytest.param("cuda", "wpt", marks=NO_CUDA),
])
def test_other_devices_and_ray_casters_render_the_cpu_image(cpu_ladder_render, device, accel):
    """``--device cuda`` runs the same kernels on a GPU (with Warp's wp.Mesh, the default there,
    and with wpt's BVH): the tiny ladder at 16 spp has the CPU render's image in expectation,
    region by region (:func:`_z_by_region`), with no dropped samples. The CPU with wp.Mesh runs
    here too, so that the comparison itself is exercised where no GPU is lent."""
    sc, ref = cpu_ladder_render
    r = _render(sc, device, accel)
    assert r.bad_samples() == 0 and np.isfinite(r.image()).all()
    z = _z_by_region(ref, r, sc)
    assert all(abs(v) <= 5.0 for v in z.values()), f"regions beyond 5 standard errors: {z}"


def test_the_region_comparison_sees_a_different_image(cpu_ladder_render):
    """The comparison above can fail: the ladder with its roughness reversed does not agree."""
    sc, ref = cpu_ladder_render
    rev = build_tiny_ladder(spp=16, roughness=tuple(reversed(TINY_ROUGHNESS)))
    z = _z_by_region(ref, _render(rev, "cpu", "wpt"), sc)
    assert any(abs(v) > 5.0 for v in z.values())
