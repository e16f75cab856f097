"""Per-pixel triangle lists (wpt.accel.pixel_lists) give every camera ray the BVH's hit.

For each scene and camera, every pixel's camera rays (8 per pixel: jittered, and at the pixel's
corners and edges, where the lists' margins matter) are traced as one packet twice with
:func:`wpt.accel.traverse.closest_hit_packet`: against the pixel's list and by the BVH walk. Asked:
the same distance and triangle on every lane (the rays are random, so exact ties between two
triangles do not occur). Also asked, so that the test exercises what it claims: most pixels
have lists; back faces of closed convex meshes and what a convex mesh covers are left out;
crowded pixels fall back to the BVH; the disk cache returns the build; a render is the same
image with and without the lists.
"""

import numpy as np
import pytest
import warp as wp
from test_traverse import _convex_meshes, _scene

from wpt import _warp
from wpt.accel.build import build
from wpt.accel.pixel_lists import MAX_LIST, pixel_lists, pixel_lists_cached
from wpt.accel.traverse import NOT_TRACED, PACKET, Accel, Cand, closest_hit_packet, closest_hit_slot, packet_of


@wp.kernel(enable_backward=False)
def _both(acc: Accel, o: wp.vec3, d: wp.array(dtype=wp.vec3), span: wp.array(dtype=wp.vec2i), cand: wp.uint64,
          t_list: wp.array(dtype=float), s_list: wp.array(dtype=int), t_bvh: wp.array(dtype=float),
          s_bvh: wp.array(dtype=int)):
    p = wp.tid()
    dx, dy, dz = packet_of(d, p)
    sp = span[p]
    t1, _j1, s1, _u1, _v1 = closest_hit_packet(acc, o, dx, dy, dz, PACKET, cand, sp[0], sp[1])
    t2, _j2, s2, _u2, _v2 = closest_hit_packet(acc, o, dx, dy, dz, PACKET, cand, 0, -1)
    for k in range(PACKET):
        i = p * PACKET + k
        ta = t1[k]
        sa = s1[k]
        tb = t2[k]
        sb = s2[k]
        # an incoherent packet: each ray goes to the single-ray walk, as in the renderer
        h, t3, _j3, s3, _u3, _v3 = closest_hit_slot(acc, o, d[i], 1.0e30, -1)
        if ta == NOT_TRACED:
            ta = wp.where(h, t3, -1.0)
            sa = wp.where(h, s3, -1)
        if tb == NOT_TRACED:
            tb = wp.where(h, t3, -1.0)
            sb = wp.where(h, s3, -1)
        t_list[i] = ta
        s_list[i] = wp.where(ta >= 0.0, sa, -1)
        t_bvh[i] = tb
        s_bvh[i] = wp.where(tb >= 0.0, sb, -1)


def _camera(eye, target, fov_deg, up=(0.0, 1.0, 0.0)):
    o = np.asarray(eye, float)
    f = np.asarray(target, float) - o
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    return o, f, r, np.cross(r, f), float(np.tan(np.radians(fov_deg) / 2))


def _rays(cam, w, h, rng):
    """8 directions per pixel (float32, pixel-major): 4 jittered, 4 at the pixel's corners and
    edge midpoints (just inside the pixel)."""
    _, f, r, u, th = cam
    jit = rng.random((w * h, PACKET, 2))
    edge = np.array([[1e-6, 1e-6], [1 - 1e-6, 1e-6], [1e-6, 1 - 1e-6], [0.5, 1 - 1e-6]])
    jit[:, 4:] = edge
    px = np.arange(w * h) % w
    py = np.arange(w * h) // w
    sx = (2 * (px[:, None] + jit[..., 0]) / w - 1) * th
    sy = (1 - 2 * (py[:, None] + jit[..., 1]) / h) * th * h / w
    d = f + sx[..., None] * r + sy[..., None] * u
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    return d.reshape(-1, 3).astype(np.float32)


def _compare(acc_data, cam, w, h, seed):
    acc = acc_data.upload("cpu")
    pl = pixel_lists(acc_data, *cam, w, h)
    cand = wp.array(pl.cand.view(Cand.numpy_dtype()) if len(pl.cand) else np.zeros(1, Cand.numpy_dtype()), dtype=Cand)
    d = _rays(cam, w, h, np.random.default_rng(seed))
    outs = [wp.zeros(len(d), dtype=float), wp.zeros(len(d), dtype=int), wp.zeros(len(d), dtype=float),
            wp.zeros(len(d), dtype=int)]
    wp.launch(_both, dim=w * h, inputs=[acc, wp.vec3(*cam[0].astype(np.float32)), wp.array(d, dtype=wp.vec3),
                                        wp.array(pl.span, dtype=wp.vec2i), wp.uint64(cand.ptr), *outs])
    t1, s1, t2, s2 = (x.numpy() for x in outs)
    assert np.array_equal(s1, s2), f"{np.sum(s1 != s2)} lanes hit another triangle"
    assert np.array_equal(t1, t2)
    return pl, t2


@pytest.fixture(scope="module")
def convex_scene():
    _warp.init()
    ms = _convex_meshes()
    meshes = [m for m, _ in ms.values()]
    return ms, build(meshes)


#: cameras around the convex scene (x: sphere 2.5, inverted sphere -2.5, bowl z 2.5, box z -2.5,
#: ellipsoid y 2.5, torus at 0, the quad at y = -1.5 extending to +-4): far, close, grazing the
#: quad's plane, with the quad reaching behind the eye, and inside the sphere's outer ball
CAMERAS = {
    "far": ((0.5, 2.0, 9.0), (0.0, 0.0, 0.0), 60.0),
    "close": ((4.2, 0.6, 1.6), (2.5, 0.0, 0.0), 50.0),
    "grazing": ((0.0, -1.45, 3.9), (0.0, -1.0, -3.0), 80.0),
    "over the quad": ((-1.0, 0.5, 1.0), (3.0, -1.5, -2.0), 90.0),
    "in the outer ball": ((2.5, 0.0, 1.0 + 1e-4), (2.5, 0.0, 0.0), 100.0),
    "behind the inverted sphere": ((-6.0, 0.3, 0.4), (0.0, 0.0, 0.0), 40.0),
}


@pytest.mark.parametrize("name", list(CAMERAS))
def test_lists_answer_like_the_bvh(convex_scene, name):
    _, acc_data = convex_scene
    eye, target, fov = CAMERAS[name]
    w, h = 96, 64
    pl, t = _compare(acc_data, _camera(eye, target, fov), w, h, seed=len(name))
    assert np.mean(pl.span[:, 1] >= 0) > 0.8  # the lists are used
    assert 0.05 < np.mean(t >= 0) < 1.0 or name in ("over the quad", "in the outer ball")


def test_lists_leave_out_back_faces_and_what_a_sphere_covers(convex_scene):
    """Seen from outside, about half of the sphere's triangles are back faces and are left out
    but for the silhouette's ring; in pixels well inside the sphere's image nothing of the
    quad behind it is listed."""
    ms, acc_data = convex_scene
    sphere = int(np.flatnonzero(acc_data.inst_mesh == list(ms).index("sphere"))[0])
    quad = int(np.flatnonzero(acc_data.inst_mesh == list(ms).index("quad"))[0])
    w, h = 96, 64
    cam = _camera((2.5, 3.0, 5.0), (2.5, 0.0, 0.0), 30.0)  # the quad lies behind the sphere
    pl, _ = _compare(acc_data, cam, w, h, seed=3)
    n_sphere = len(ms["sphere"][0][1])
    listed = np.unique(pl.cand["slot"][pl.cand["inst"] == sphere])
    assert 0.3 * n_sphere < len(listed) < 0.7 * n_sphere
    # pixels whose 8 lanes all hit the sphere well inside its image: no quad triangle listed
    first, count = pl.span[:, 0], pl.span[:, 1]
    centre = np.zeros((h, w), bool)
    centre[h // 2 - 8:h // 2 + 8, w // 2 - 8:w // 2 + 8] = True
    for p in np.flatnonzero(centre.ravel()):
        assert count[p] >= 1
        assert not np.any(pl.cand["inst"][first[p]:first[p] + count[p]] == quad)
    # the quad is seen beside the sphere, and there it is listed
    assert np.any(pl.cand["inst"] == quad)


def test_crowded_pixels_walk_the_bvh():
    """A soup of overlapping random triangles puts more than MAX_LIST triangles in many pixels:
    those pixels get count -1 and their packets walk the BVH, the others use their lists, and
    every lane agrees."""
    _warp.init()
    rng = np.random.default_rng(5)
    acc_data = build(_scene(rng))
    pl, _ = _compare(acc_data, _camera((0.0, 1.0, 9.0), (0.0, 0.0, 0.0), 70.0), 80, 48, seed=9)
    assert pl.fallback > 20 and np.mean(pl.span[:, 1] >= 0) > 0.3
    assert np.all(pl.span[pl.span[:, 1] >= 0, 1] <= MAX_LIST)


def test_disk_cached_lists_are_the_lists(convex_scene, tmp_path, monkeypatch):
    monkeypatch.setenv("WPT_CACHE_DIR", str(tmp_path))
    _, acc_data = convex_scene
    cam = _camera(*CAMERAS["far"])
    ref = pixel_lists(acc_data, *cam, 40, 24)
    for _ in range(2):  # fills the cache, then reads it back
        got = pixel_lists_cached(acc_data, *cam, 40, 24)
        assert np.array_equal(got.span, ref.span) and np.array_equal(got.cand, ref.cand)
        assert got.fallback == ref.fallback
    assert any((tmp_path / "pixels").iterdir())


def test_render_is_the_same_with_and_without_lists(tiny_ladder, monkeypatch):
    from wpt.render import renderer as render
    images = []
    for lists in (True, False):
        monkeypatch.setattr(render, "CAMERA_LISTS", lists)
        r = render.Renderer(tiny_ladder, threads=2, accel="wpt")
        assert hasattr(r, "pixel_lists") == lists
        r.add_samples(0, tiny_ladder.spp)
        images.append(r.accum.numpy())
    assert np.array_equal(images[0], images[1])


def test_lists_built_in_bands_are_the_same(convex_scene, monkeypatch):
    """A large image's (triangle, pixel) pairs are examined a band of rows at a time; the
    bands change nothing."""
    from wpt.accel import pixel_lists as primary
    _, acc_data = convex_scene
    cam = _camera(*CAMERAS["close"])
    ref = pixel_lists(acc_data, *cam, 64, 40)
    monkeypatch.setattr(primary, "BAND_PAIRS", 500)
    got = pixel_lists(acc_data, *cam, 64, 40)
    assert np.array_equal(got.span, ref.span) and np.array_equal(got.cand, ref.cand)
