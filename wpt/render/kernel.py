"""The path-tracing kernel, generated per scene so it holds only what the scene uses.

:func:`make_path_kernel` takes the NDFs and material kinds present and whether the scene has an
area light and an environment; NDFs, kinds and light code that are absent are not generated
(``wp.static`` dispatch, ``module="unique"``: one cached module per configuration). Every sweep
parameter (roughness, spp, seed, ...) is a kernel argument or array, never a baked constant.
Scene data reaches the kernel as a few structs (:class:`Surfaces`, :class:`Materials`,
:class:`Lights`, :class:`Camera`, :class:`Film`, :class:`Pass`, and the accel's
:class:`wpt.accel.traverse.Accel`).

Integrator (unidirectional path tracing, like Mitsuba 3's ``path``):
- at most ``max_depth`` path segments; emission is added at every hit, NEE at every scattering
  vertex that can still add a segment;
- next-event estimation picks the environment or the area lights with probability 1/2 each
  (1 when only one is present); area lights are sampled uniformly in area over all emitting
  triangles, the constant environment cosine-weighted about the shading normal;
- NEE and BSDF sampling are combined by multiple importance sampling (power heuristic);
  delta lobes skip NEE and count emission fully; a lobe whose eval is a stochastic estimate (the
  random walk) weighs both strategies with one deterministic approximate pdf, which keeps the
  weights summing to 1 and so the estimate unbiased;
- Russian roulette only after ``rr_depth`` bounces, q = min(max(throughput), 0.95);
- surfaces are shaded two-sided (a back-face hit flips the normals); area lights emit on the
  side their winding faces, and do not reflect;
- with wpt's BVH the camera rays of a pixel's pass are traced as one packet, against the
  pixel's list of the triangles they can hit (:mod:`wpt.accel.pixel_lists`; crowded pixels walk
  the BVH), and a ray leaving a convex mesh skips that mesh (:mod:`wpt.accel.traverse`); none of
  this changes which surface a ray hits.
The estimator is unbiased; a sample whose value is not finite is dropped and counted.

Sample ``s`` of pixel ``p`` draws from its own stream (:func:`sample_stream`: ``seed`` and the key
``p * spp_stride + s``) in a fixed order (camera jitter; per vertex: the light sample's three
numbers where NEE runs, the BSDF sample's two, the roulette's one; with a random-walk conductor
in the scene also one seed for the NEE eval and one for the BSDF sample, each the start of the
walk's own stream), so an image does not depend on
threads or launch chunks.
"""

from __future__ import annotations

import warp as wp

from wpt import _warp
from wpt.accel.traverse import (
    NOT_TRACED,
    PACKET,
    Accel,
    _vecp,
    _vecpi,
    any_hit_skip,
    closest_hit_packet,
    closest_hit_slot,
    skip_after,
    tris_of,
)
from wpt.core.bsdf import MaterialIds, make_bsdf
from wpt.core.shading import (
    INV_PI,
    cosine_hemisphere_pdf,
    onb_from_normal,
    sample_cosine_hemisphere,
    to_local,
    to_world,
)

_vecpu = wp.types.vector(length=PACKET, dtype=wp.uint32)  # the random states of a packet's samples


@wp.struct
class Surfaces:
    """Per-triangle shading data (by slot with wpt's BVH, by face with a ``wp.Mesh``): the corners'
    normals and the winding normal (``face_shade[f, 0..2]``, ``[f, 3]``), the corners' tangents
    (``face_tangent[f, 0..2]``, unnormalized; read only by a kernel built anisotropic), the material
    (or -1 - emitter for a light); the ``wp.Mesh`` id, and the camera packets' per-pixel triangle
    lists (``pix_span`` into the records at ``pix_cand``; span count -1: walk the BVH)."""

    face_shade: wp.array2d(dtype=wp.vec3)
    face_tangent: wp.array2d(dtype=wp.vec3)
    face_mat: wp.array(dtype=int)
    mesh: wp.uint64
    pix_span: wp.array(dtype=wp.vec2i)
    pix_cand: wp.uint64


@wp.struct
class Materials:
    """The typed material records (:mod:`wpt.core.bsdf.material`), their table rows and whether
    each is a delta lobe (no next-event estimation)."""

    ids: wp.array(dtype=MaterialIds)
    par: wp.array2d(dtype=float)
    tab: wp.array2d(dtype=float)
    delta: wp.array(dtype=int)


@wp.struct
class Lights:
    """Emitting triangles (corner p0, edges e1, e2, normal, radiance; ``cdf``: cumulative areas,
    ``area`` their sum) and the constant environment's radiance."""

    p0: wp.array(dtype=wp.vec3)
    e1: wp.array(dtype=wp.vec3)
    e2: wp.array(dtype=wp.vec3)
    n: wp.array(dtype=wp.vec3)
    le: wp.array(dtype=wp.vec3)
    cdf: wp.array(dtype=float)
    area: float
    env: wp.vec3


@wp.struct
class Camera:
    """Pinhole camera (:func:`wpt.scene.camera.camera_basis`) and the image size."""

    origin: wp.vec3
    fwd: wp.vec3
    right: wp.vec3
    up: wp.vec3
    tan_half_x: float
    width: int
    height: int


@wp.struct
class Film:
    """Per-pixel sums of the samples' radiance and its square, dropped samples and rays cast."""

    accum: wp.array(dtype=wp.vec3)
    accum2: wp.array(dtype=wp.vec3)
    bad: wp.array(dtype=int)
    rays: wp.array(dtype=wp.int64)


@wp.struct
class Pass:
    """One launch: pixels from ``pix_offset``, samples [s_begin, s_end) of ``spp_stride``."""

    pix_offset: int
    s_begin: int
    s_end: int
    spp_stride: int
    seed: int
    max_depth: int
    rr_depth: int


@wp.func
def mis_power(a: float, b: float):
    """Power-heuristic weight a^2 / (a^2 + b^2) of a strategy with pdf a against one with pdf b,
    written with the ratio of the two so that pdfs above ~1e19 (whose squares overflow float32)
    give the right weight instead of inf/inf."""
    if a <= 0.0:
        return 0.0
    if a >= b:
        r = b / a
        return 1.0 / (1.0 + r * r)
    r = a / b
    return r * r / (1.0 + r * r)


@wp.func
def _finite(x: float):
    """Neither inf nor NaN (a NaN fails every comparison); inline, where ``wp.isfinite`` is a call."""
    return wp.abs(x) <= 3.4028234663852886e38


@wp.func(inline=True)
def sample_stream(pix: int, s: int, pas: Pass):
    """The random state of sample ``s`` of pixel ``pix``."""
    key = wp.int64(pix) * wp.int64(pas.spp_stride) + wp.int64(s)
    off = int(key & wp.int64(0x7FFFFFFF)) ^ int(key >> wp.int64(31))
    return wp.rand_init(pas.seed, off)


@wp.func(inline=True)
def surface_frame(surf: Surfaces, face: int, u: float, v: float, rd: wp.vec3):
    """(ng, nf, ns) at a hit: the geometric normal facing the ray, the winding normal (for the
    skip test) and the interpolated shading normal, flipped with ng (two-sided shading) and
    replaced by ng where it faces away from the ray."""
    ng = surf.face_shade[face, 3]
    nf = ng
    ns = wp.normalize(surf.face_shade[face, 0] * u + surf.face_shade[face, 1] * v
                      + surf.face_shade[face, 2] * (1.0 - u - v))
    if wp.dot(ng, rd) > 0.0:
        ng = -ng
        ns = -ns
    if wp.dot(ns, rd) >= 0.0:
        ns = ng
    return ng, nf, ns


@wp.func(inline=True)
def tangent_frame(surf: Surfaces, face: int, u: float, v: float, ns: wp.vec3):
    """(t, b) at a hit for an anisotropic material: the corners' tangents interpolated like the
    normals, made orthogonal to the shading normal (Gram-Schmidt) and normalized, b = ns x t; the
    frame of :func:`onb_from_normal` where that tangent vanishes (a sphere rule's pole, a tangent
    along the normal)."""
    tv = (surf.face_tangent[face, 0] * u + surf.face_tangent[face, 1] * v
          + surf.face_tangent[face, 2] * (1.0 - u - v))
    t = tv - ns * wp.dot(tv, ns)
    len2 = wp.dot(t, t)
    if not (len2 > 1.0e-12 * wp.dot(tv, tv)) or len2 == 0.0:  # guard: tangent-degenerate (NaN too)
        return onb_from_normal(ns)
    t = t / wp.sqrt(len2)
    return t, wp.cross(ns, t)


@wp.func(inline=True)
def pick_emitter(lights: Lights, uu: float):
    """The emitting triangle whose cumulative area brackets ``uu`` in [0, 1) (binary search)."""
    n_light = lights.cdf.shape[0] - 1
    x = wp.min(uu, 0.99999994) * lights.cdf[n_light]
    lo = int(0)
    hi = n_light
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if lights.cdf[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@wp.func(inline=True)
def russian_roulette(beta: wp.vec3, u: float):
    """(survives, beta / q) with survival probability q = min(max(beta), 0.95)."""
    qc = wp.min(wp.max(beta[0], wp.max(beta[1], beta[2])), 0.95)
    if u >= qc:
        return False, beta
    return True, beta / qc


@wp.func(inline=True)
def camera_packet(cam: Camera, pix: int, g: int, n_g: int, pas: Pass):
    """The camera rays of samples g .. g + n_g - 1 of a pixel, through uniform points of the pixel
    (box filter), as direction lanes (dx, dy, dz), with each sample's random state after its two
    jitter numbers. The scalar form (2 (px + u) / width - 1) tan and normalize(fwd + sx right +
    sy up), done on all lanes at once: the same values."""
    px = pix % cam.width
    py = pix // cam.width
    aspect = float(cam.height) / float(cam.width)
    rx = _vecp()
    ry = _vecp()
    rngs = _vecpu()
    for k in range(wp.static(PACKET)):
        if k < n_g:
            rng = sample_stream(pix, g + k, pas)
            rx[k] = wp.randf(rng)
            ry[k] = wp.randf(rng)
            rngs[k] = rng
    th = cam.tan_half_x
    sx = (wp.cw_div((_vecp(float(px)) + rx) * 2.0, _vecp(float(cam.width))) - _vecp(1.0)) * th
    sy = (_vecp(1.0) - wp.cw_div((_vecp(float(py)) + ry) * 2.0, _vecp(float(cam.height)))) * th * aspect
    dx = _vecp(cam.fwd[0]) + sx * cam.right[0] + sy * cam.up[0]
    dy = _vecp(cam.fwd[1]) + sx * cam.right[1] + sy * cam.up[1]
    dz = _vecp(cam.fwd[2]) + sx * cam.right[2] + sy * cam.up[2]
    ln = wp.cw_mul(dx, dx) + wp.cw_mul(dy, dy) + wp.cw_mul(dz, dz)
    for k in range(wp.static(PACKET)):
        ln[k] = wp.sqrt(ln[k])
        if not (ln[k] > 0.0):  # wp.normalize's zero vector
            dx[k] = 0.0
            dy[k] = 0.0
            dz[k] = 0.0
            ln[k] = 1.0
    return wp.cw_div(dx, ln), wp.cw_div(dy, ln), wp.cw_div(dz, ln), rngs


def _ray_casting(own_accel: bool, packets: bool):
    """(trace, occluded, skip_for, material_of, camera_hits) for wpt's BVH or a ``wp.Mesh``."""

    @wp.func(inline=True)
    def trace(acc: Accel, surf: Surfaces, o: wp.vec3, d: wp.vec3, tmax: float, skip: int):
        """(hit, t, face, u, v, instance). With wpt's BVH ``face`` is the triangle's slot (shared
        by the instances of one shape) and the shading arrays are indexed by slot, materials by
        instance; with a wp.Mesh ``face`` is the global face and the instance is 0."""
        if wp.static(own_accel):
            h, t, j, slot, u, v = closest_hit_slot(acc, o, d, tmax, skip)
            return h, t, slot, u, v, j
        else:
            q = wp.mesh_query_ray(surf.mesh, o, d, tmax)
            return q.result, q.t, q.face, q.u, q.v, 0

    @wp.func(inline=True)
    def occluded(acc: Accel, surf: Surfaces, o: wp.vec3, d: wp.vec3, tmax: float, skip: int):
        if wp.static(own_accel):
            return any_hit_skip(acc, o, d, tmax, skip)
        else:
            return wp.mesh_query_ray_anyhit(surf.mesh, o, d, tmax)

    @wp.func(inline=True)
    def skip_for(acc: Accel, inst: int, face_n: wp.vec3, d: wp.vec3):
        """The instance a ray leaving the surface cannot hit again (wpt.accel.build.convexity), so
        that wpt's BVH need not traverse it; -1 with a wp.Mesh."""
        if wp.static(own_accel):
            return skip_after(acc, inst, face_n, d)
        else:
            return -1

    @wp.func(inline=True)
    def material_of(acc: Accel, surf: Surfaces, face: int, inst: int):
        """Material of a hit (>= 0), or -1 - the emitting triangle's index for a light."""
        if wp.static(own_accel):
            m = surf.face_mat[inst]
            if m < 0:
                m -= tris_of(acc)[face].face  # a light mesh's faces are consecutive emitters
            return m
        else:
            return surf.face_mat[face]

    @wp.func(inline=True)
    def camera_hits(acc: Accel, o: wp.vec3, dx: _vecp, dy: _vecp, dz: _vecp, n: int, span: wp.vec2i, cand: wp.uint64):
        """The primary hits of a pixel's pass (wpt's BVH; ``span``: the pixel's list of triangles
        in ``cand``), or nothing (a wp.Mesh traces them one by one in the path loop)."""
        if wp.static(packets):
            return closest_hit_packet(acc, o, dx, dy, dz, n, cand, span[0], span[1])
        else:
            return _vecp(), _vecpi(), _vecpi(), _vecp(), _vecp()

    return trace, occluded, skip_for, material_of, camera_hits


def _emission(has_area: bool, has_env: bool, p_env: float):
    """(env_emission, light_emission): what a path gains where it leaves the scene or reaches an
    area light, MIS-weighted against next-event estimation after a non-delta bounce."""

    @wp.func(inline=True)
    def env_emission(lights: Lights, beta: wp.vec3, rd: wp.vec3, prev_pdf: float, prev_delta: int, prev_n: wp.vec3):
        if wp.static(has_env):
            w = 1.0
            if prev_delta == 0:
                lp = wp.static(p_env) * wp.max(wp.dot(prev_n, rd), 0.0) * INV_PI
                w = mis_power(prev_pdf, lp)
            return wp.cw_mul(beta, lights.env) * w
        return wp.vec3(0.0)

    @wp.func(inline=True)
    def light_emission(lights: Lights, e: int, beta: wp.vec3, rd: wp.vec3, t: float, prev_pdf: float, prev_delta: int):
        if wp.static(has_area):
            cos_l = -wp.dot(lights.n[e], rd)
            if cos_l > 0.0:
                w = 1.0
                if prev_delta == 0:
                    lp = wp.static(1.0 - p_env) * t * t / (cos_l * lights.area)
                    w = mis_power(prev_pdf, lp)
                return wp.cw_mul(beta, lights.le[e]) * w
        return wp.vec3(0.0)

    return env_emission, light_emission


def _light_sampling(has_area: bool, has_env: bool, both: bool, p_env: float):
    """sample_light(lights, p, t, b, ns, wo, ul, u1, u2) -> (ok, wl local, wd world, pdf, reach,
    radiance): the environment (cosine about ns) with probability p_env, else a uniform point on
    an emitting triangle chosen by area."""

    @wp.func(inline=True)
    def sample_light(lights: Lights, p: wp.vec3, t: wp.vec3, b: wp.vec3, ns: wp.vec3, wo: wp.vec3, ul: float,
                     u1: float, u2: float):
        use_env = False
        if wp.static(has_env):
            use_env = ul < wp.static(p_env)
        ok = False
        wl = wp.vec3(0.0)
        wd = wp.vec3(0.0)
        lpdf = float(0.0)
        reach = float(0.0)
        le = wp.vec3(0.0)
        if use_env:
            wl = sample_cosine_hemisphere(u1, u2, wo)
            lpdf = wp.static(p_env) * cosine_hemisphere_pdf(wl)
            if lpdf > 0.0:
                wd = to_world(wl, t, b, ns)
                reach = 1.0e30
                le = lights.env
                ok = True
        else:
            if wp.static(has_area):
                uu = ul
                if wp.static(both):
                    uu = (ul - wp.static(p_env)) / wp.static(1.0 - p_env)
                e = pick_emitter(lights, uu)
                su = wp.sqrt(u1)
                pl = lights.p0[e] + lights.e1[e] * (1.0 - su) + lights.e2[e] * (u2 * su)
                d = pl - p
                dist2 = wp.dot(d, d)
                dist = wp.sqrt(dist2)
                wd = d / dist
                cos_l = -wp.dot(lights.n[e], wd)
                wl = to_local(wd, t, b, ns)
                if cos_l > 0.0 and wl[2] > 0.0:
                    lpdf = wp.static(1.0 - p_env) * dist2 / (cos_l * lights.area)
                    reach = dist * 0.999
                    le = lights.le[e]
                    ok = True
        return ok, wl, wd, lpdf, reach, le

    return sample_light


def make_path_kernel(ndfs, kinds, has_area: bool, has_env: bool, own_accel: bool = True, packets: bool = True,
                     multiscatter=(), anisotropic: bool = False):
    """Build the path-tracing kernel for one scene configuration (see the module docstring).

    ``kinds`` are material kind names. ``own_accel`` casts rays with wpt's two-level BVH
    (:mod:`wpt.accel.traverse`, faster on the CPU); otherwise with ``wp.mesh_query_ray`` on a
    ``wp.Mesh`` (Warp's GPU BVH on CUDA). With ``packets`` (and ``own_accel``) the camera rays of a
    pixel's pass are traced as one packet (:func:`wpt.accel.traverse.closest_hit_packet`), against
    the pixel's list; the hits are the single rays' either way. ``anisotropic`` compiles in the
    anisotropic lobe and, for its materials, the shading frame along the surface's tangents.
    """
    bsdf = make_bsdf(ndfs, kinds, multiscatter, anisotropic)
    stochastic = bsdf.stochastic  # a lobe reads a seed: draw one per eval and sample (else none is drawn)
    both = bool(has_area and has_env)
    packets = bool(packets and own_accel)
    p_env = 0.5 if both else (1.0 if has_env else 0.0)  # the probability that NEE picks the environment
    tag = _warp.config_tag("path", [n.name for n in ndfs], tuple(kinds), has_area, has_env, own_accel, packets,
                           tuple(multiscatter), bool(anisotropic))
    trace, occluded, skip_for, material_of, camera_hits = _ray_casting(own_accel, packets)
    env_emission, light_emission = _emission(has_area, has_env, p_env)
    sample_light = _light_sampling(has_area, has_env, both, p_env)

    @wp.func(inline=True)
    def shading_frame(surf: Surfaces, mats: Materials, m: int, face: int, u: float, v: float, ns: wp.vec3):
        """(t, b) of the local frame: along the surface's tangents for an anisotropic material
        (:func:`tangent_frame`), else any frame about ns (:func:`onb_from_normal`)."""
        if wp.static(anisotropic):
            if mats.ids[m].anisotropic != 0:
                return tangent_frame(surf, face, u, v, ns)
        return onb_from_normal(ns)

    @wp.func(inline=True)
    def next_event(acc: Accel, surf: Surfaces, mats: Materials, lights: Lights, m: int, inst: int, p: wp.vec3,
                   ng: wp.vec3, nf: wp.vec3, ns: wp.vec3, t: wp.vec3, b: wp.vec3, wo: wp.vec3, lam_o: float,
                   eps: float, beta: wp.vec3, ul: float, u1: float, u2: float, skip: int, seed: int):
        """(radiance, shadow rays): a light sample's contribution through ``beta``, MIS-weighted
        against the BSDF's own sampling, if its shadow ray is unoccluded."""
        ok, wl, wd, lpdf, reach, le = sample_light(lights, p, t, b, ns, wo, ul, u1, u2)
        if not ok:
            return wp.vec3(0.0), wp.int64(0)
        o = p + ng * wp.where(wp.dot(wd, ng) > 0.0, eps, -eps)
        if occluded(acc, surf, o, wd, reach, skip_for(acc, inst, nf, wd)):
            return wp.vec3(0.0), wp.int64(1)
        f, bp = bsdf.eval_pdf(wo, wl, lam_o, mats.ids, mats.par, m, mats.tab, seed)
        return wp.cw_mul(beta, wp.cw_mul(f, le)) * (mis_power(lpdf, bp) / lpdf), wp.int64(1)

    @wp.func(inline=True)
    def trace_path(acc: Accel, surf: Surfaces, mats: Materials, lights: Lights, pas: Pass, o: wp.vec3, d: wp.vec3,
                   rng: wp.uint32, first_traced: bool, ft: float, finst: int, fface: int, fu: float, fv: float):
        """(radiance, rays cast) of one path from ``o`` along ``d``; the first hit is given
        (``first_traced``: t >= 0 for a hit, from the camera packet) or traced here."""
        ro = o
        rd = d
        beta = wp.vec3(1.0)
        radiance = wp.vec3(0.0)
        n_rays = wp.int64(0)
        prev_pdf = float(0.0)
        prev_delta = int(1)
        prev_n = wp.vec3(0.0, 0.0, 1.0)
        skip = int(-1)  # an instance the next ray cannot hit (see skip_for)
        for depth in range(pas.max_depth):
            # the ray's closest hit
            hit = ft >= 0.0
            qt = ft
            qface = fface
            qu = fu
            qv = fv
            qinst = finst
            if depth > 0 or not first_traced:
                hit, qt, qface, qu, qv, qinst = trace(acc, surf, ro, rd, 1.0e30, skip)
            n_rays += wp.int64(1)
            if not hit:
                radiance += env_emission(lights, beta, rd, prev_pdf, prev_delta, prev_n)
                break
            m = material_of(acc, surf, qface, qinst)
            if m < 0:
                radiance += light_emission(lights, -1 - m, beta, rd, qt, prev_pdf, prev_delta)
                break
            # the surface's shading frame
            p = ro + rd * qt
            ng, nf, ns = surface_frame(surf, qface, qu, qv, rd)
            if depth + 1 >= pas.max_depth:
                break
            t, b = shading_frame(surf, mats, m, qface, qu, qv, ns)
            wo = to_local(-rd, t, b, ns)
            lam_o = bsdf.lambda_o(wo, mats.ids, mats.par, m, mats.tab)  # shared by the light and BSDF samples
            eps = 1.0e-4 * (1.0 + wp.max(wp.abs(p[0]), wp.max(wp.abs(p[1]), wp.abs(p[2]))))
            # next-event estimation
            if mats.delta[m] == 0:
                ul = wp.randf(rng)
                u1 = wp.randf(rng)
                u2 = wp.randf(rng)
                seed_nee = int(0)
                if wp.static(stochastic):
                    seed_nee = wp.randi(rng)
                l_nee, r_nee = next_event(acc, surf, mats, lights, m, qinst, p, ng, nf, ns, t, b, wo, lam_o, eps, beta,
                                          ul, u1, u2, skip, seed_nee)
                radiance += l_nee
                n_rays += r_nee
            # BSDF sampling: the next ray
            u0 = wp.randf(rng)
            u1b = wp.randf(rng)
            seed_bsdf = int(0)
            if wp.static(stochastic):
                seed_bsdf = wp.randi(rng)
            wi, weight, pdf, delta = bsdf.sample(wo, u0, u1b, lam_o, mats.ids, mats.par, m, mats.tab, seed_bsdf)
            if pdf <= 0.0 and delta == 0:
                break
            beta = wp.cw_mul(beta, weight)
            prev_pdf = pdf
            prev_delta = delta
            prev_n = ns
            rd = wp.normalize(to_world(wi, t, b, ns))
            ro = p + ng * wp.where(wp.dot(rd, ng) > 0.0, eps, -eps)
            skip = skip_for(acc, qinst, nf, rd)
            # Russian roulette
            if depth + 1 >= pas.rr_depth:
                alive, beta = russian_roulette(beta, wp.randf(rng))
                if not alive:
                    break
        return radiance, n_rays

    @wp.kernel(enable_backward=False, module="unique")
    def path_kernel(acc: Accel, surf: Surfaces, mats: Materials, lights: Lights, cam: Camera, film: Film, pas: Pass):
        pix = pas.pix_offset + wp.tid()
        if pix >= cam.width * cam.height:
            return
        sum_l = wp.vec3(0.0)
        sum_l2 = wp.vec3(0.0)
        n_bad = int(0)
        n_rays = wp.int64(0)
        span = wp.vec2i(0, -1)
        if wp.static(packets):
            span = surf.pix_span[pix]
        for g in range(pas.s_begin, pas.s_end, PACKET):
            n_g = wp.min(PACKET, pas.s_end - g)
            if wp.static(packets):
                if span[1] == 0:
                    # an empty list: every camera ray of the pixel misses, so each sample's
                    # radiance is the environment's (beta 1, MIS weight 1): the path loop's sums,
                    # added in the same order, without drawing the samples' random numbers
                    # (each sample's stream is its own: skipping it shifts no other)
                    if wp.static(has_env):
                        for k in range(n_g):
                            sum_l += lights.env
                            sum_l2 += wp.cw_mul(lights.env, lights.env)
                    n_rays += wp.int64(n_g)
                    continue
            dx, dy, dz, rngs = camera_packet(cam, pix, g, n_g, pas)
            pt, pj, ps, pu, pv = camera_hits(acc, cam.origin, dx, dy, dz, n_g, span, surf.pix_cand)
            for k in range(n_g):
                first = wp.static(packets) and pt[k] != NOT_TRACED
                radiance, rays = trace_path(acc, surf, mats, lights, pas, cam.origin, wp.vec3(dx[k], dy[k], dz[k]),
                                            rngs[k], first, pt[k], pj[k], ps[k], pu[k], pv[k])
                n_rays += rays
                if _finite(radiance[0]) and _finite(radiance[1]) and _finite(radiance[2]):
                    sum_l += radiance
                    sum_l2 += wp.cw_mul(radiance, radiance)
                else:
                    n_bad += 1
        film.accum[pix] = film.accum[pix] + sum_l
        film.accum2[pix] = film.accum2[pix] + sum_l2
        film.bad[pix] = film.bad[pix] + n_bad
        film.rays[pix] = film.rays[pix] + n_rays
        if pas.s_begin == -1 - tag:
            film.bad[pix] = 0  # never reached: folds the sources and the configuration into the module hash

    # the kernel's own flag leaves the module's functions with adjoints; drop them (compile time)
    path_kernel.module.options["enable_backward"] = False
    return path_kernel


def generated_source(kernel) -> str:
    """The C++ Warp generates for a kernel's module on the CPU (to check what was compiled in).

    Warp has no public call for this: its private ``ModuleBuilder`` is used where it exists; where
    it does not (another Warp version), the module is loaded and the C++ file Warp keeps beside
    the binary in its kernel cache is read."""
    _warp.init()
    module = kernel.module
    try:
        from warp._src.context import ModuleBuilder
    except ImportError:
        return _cached_source(module)
    return ModuleBuilder(module, module.options).codegen("cpu")


def _cached_source(module) -> str:
    """The generated C++ of a module from Warp's kernel cache (after loading it on the CPU)."""
    import pathlib

    wp.load_module(module, device="cpu")
    files = sorted(pathlib.Path(wp.config.kernel_cache_dir).glob(f"wp_{module.name}_*/*.cpp"),
                   key=lambda p: p.stat().st_mtime)
    if not files:
        raise RuntimeError(f"no generated source of module {module.name!r} in Warp's kernel cache")
    return files[-1].read_text()
