"""The path-tracing kernel holds only what its scene uses (checked on the generated C++)."""

import dataclasses

import pytest

from wpt import scene as S
from wpt.kernels import generated_source
from wpt.render import get_kernel, scene_config

# Source lines that only a given NDF / feature puts into the generated code (Warp copies each
# Python statement into the C++ as a comment).
MARKERS = {
    "beckmann": "_visible_cdf(x, g, k)",  # Beckmann visible-normal inversion
    "phong": "log1p_(-s2)",  # Blinn-Phong D
    "gaussian": "tab[row, tables.TAB_K]",  # Gaussian normalization
    "trowbridge_reitz": "e = (a * a - one) * c2 + one",  # the ellipsoid form
    "ggx": "e = a * a + tan2",  # Walter's tan form
    "area": "light_cdf[mid]",  # area-light sampling
    "plastic": "plastic_spec_prob(wo, mats, m, tab)",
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


def test_configs_get_distinct_kernels():
    a = get_kernel(scene_config(S.default_ladder("ggx", (0.5,), spp=1)))
    b = get_kernel(scene_config(S.default_ladder("phong", (0.5,), spp=1)))
    assert a is not b
    assert a.module.name != b.module.name or generated_source(a) != generated_source(b)


def _nvrtc_available():
    import warp as wp

    from wpt import _warp

    _warp.init()
    rt = wp._src.context.runtime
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
