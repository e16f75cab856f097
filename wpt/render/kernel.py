"""The path-tracing kernel, generated per scene so it holds only what the scene uses.

:func:`make_path_kernel` takes the NDFs and material kinds present and whether the scene has an
area light and an environment; NDFs, kinds and light code that are absent are not generated
(``wp.static`` dispatch, ``module="unique"``: one cached module per configuration). Every sweep
parameter (roughness, spp, seed, ...) is a kernel argument or array, never a baked constant.

Integrator (unidirectional path tracing, like Mitsuba 3's ``path``):
- at most ``max_depth`` path segments; emission is added at every hit, NEE at every scattering
  vertex that can still add a segment;
- next-event estimation picks the environment or the area lights with probability 1/2 each
  (1 when only one is present); area lights are sampled uniformly in area over all emitting
  triangles, the constant environment cosine-weighted about the shading normal;
- NEE and BSDF sampling are combined by multiple importance sampling (power heuristic);
  delta lobes skip NEE and count emission fully;
- Russian roulette only after ``rr_depth`` bounces, q = min(max(throughput), 0.95);
- surfaces are shaded two-sided (a back-face hit flips the normals); area lights emit on the
  side their winding faces, and do not reflect;
- with wpt's BVH the camera rays of a pixel's pass are traced as one packet, against the
  pixel's list of the triangles they can hit (:mod:`wpt.accel.pixel_lists`; crowded pixels walk the BVH),
  and a ray leaving a convex mesh skips that mesh (:mod:`wpt.accel.traverse`); none of this changes
  which surface a ray hits.
The estimator is unbiased; a sample whose value is not finite is dropped and counted.
"""

from __future__ import annotations

import warp as wp

from wpt import _warp
from wpt.core.bsdf import make_bsdf
from wpt.accel.traverse import (NOT_TRACED, PACKET, Accel, _vecp, _vecpi, any_hit_skip, closest_hit_packet, closest_hit_slot,
                          skip_after, tris_of)
from wpt.core.shading import INV_PI, cosine_hemisphere_pdf, onb_from_normal, sample_cosine_hemisphere, to_local, to_world

_vecpu = wp.types.vector(length=PACKET, dtype=wp.uint32)  # the random states of a packet's samples


@wp.func
def _power(a: float, b: float):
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


def make_path_kernel(ndfs, kinds, has_area: bool, has_env: bool, own_accel: bool = True, packets: bool = True):
    """Build the path-tracing kernel for one scene configuration (see the module docstring).

    ``own_accel`` casts rays with wpt's two-level BVH (:mod:`wpt.accel.traverse`, faster on the CPU);
    otherwise with ``wp.mesh_query_ray`` on a ``wp.Mesh`` (Warp's GPU BVH on CUDA). With
    ``packets`` (and ``own_accel``) the camera rays of a pixel's pass are traced as one packet
    (:func:`wpt.accel.traverse.closest_hit_packet`), against the pixel's list (``pix_span`` into the
    :class:`wpt.accel.traverse.Cand` records at ``pix_cand``; span count -1: walk the BVH); the hits
    are the single rays' either way.
    """
    fns = make_bsdf(ndfs, kinds)
    lambda_o, eval_pdf_lo, sample_lo = fns.lambda_o, fns.eval_pdf_lo, fns.sample_lo
    both = bool(has_area and has_env)
    packets = bool(packets and own_accel)
    tag = _warp.config_tag("path", [n.name for n in ndfs], tuple(kinds), has_area, has_env, own_accel, packets)

    @wp.func
    def trace(acc: Accel, mesh: wp.uint64, o: wp.vec3, d: wp.vec3, tmax: float, skip: int):
        """(hit, t, face, u, v, instance). With wpt's BVH ``face`` is the triangle's slot (shared
        by the instances of one shape) and the shading arrays are indexed by slot, materials by
        instance; with a wp.Mesh ``face`` is the global face and the instance is 0."""
        if wp.static(own_accel):
            h, t, j, slot, u, v = closest_hit_slot(acc, o, d, tmax, skip)
            return h, t, slot, u, v, j
        else:
            q = wp.mesh_query_ray(mesh, o, d, tmax)
            return q.result, q.t, q.face, q.u, q.v, 0

    @wp.func
    def material_of(acc: Accel, face_mat: wp.array(dtype=int), face: int, inst: int):
        """Material of a hit (>= 0), or -1 - the emitting triangle's index for a light."""
        if wp.static(own_accel):
            m = face_mat[inst]
            if m < 0:
                m -= tris_of(acc)[face].face  # a light mesh's faces are consecutive emitters
            return m
        else:
            return face_mat[face]

    @wp.func
    def camera_hits(acc: Accel, o: wp.vec3, dx: _vecp, dy: _vecp, dz: _vecp, n: int, span: wp.vec2i, cand: wp.uint64):
        """The primary hits of a pixel's pass (wpt's BVH; ``span``: the pixel's list of
        triangles in ``cand``, wpt.accel.pixel_lists), or nothing (a wp.Mesh traces them one by one in
        the path loop). The path kernel settles an empty list (the sky) before it comes here."""
        if wp.static(packets):
            return closest_hit_packet(acc, o, dx, dy, dz, n, cand, span[0], span[1])
        else:
            return _vecp(), _vecpi(), _vecpi(), _vecp(), _vecp()

    @wp.func
    def occluded(acc: Accel, mesh: wp.uint64, o: wp.vec3, d: wp.vec3, tmax: float, skip: int):
        if wp.static(own_accel):
            return any_hit_skip(acc, o, d, tmax, skip)
        else:
            return wp.mesh_query_ray_anyhit(mesh, o, d, tmax)

    @wp.func
    def skip_for(acc: Accel, inst: int, face_n: wp.vec3, d: wp.vec3):
        """The instance a ray leaving the surface cannot hit again (wpt.accel.build.convexity), so
        that wpt's BVH need not traverse it; -1 with a wp.Mesh."""
        if wp.static(own_accel):
            return skip_after(acc, inst, face_n, d)
        else:
            return -1

    @wp.kernel(enable_backward=False, module="unique")
    def path_kernel(
        acc: Accel,
        mesh: wp.uint64,
        face_shade: wp.array2d(dtype=wp.vec3),
        face_mat: wp.array(dtype=int),
        mats: wp.array2d(dtype=float),
        tab: wp.array2d(dtype=float),
        mat_delta: wp.array(dtype=int),
        light_p0: wp.array(dtype=wp.vec3),
        light_e1: wp.array(dtype=wp.vec3),
        light_e2: wp.array(dtype=wp.vec3),
        light_n: wp.array(dtype=wp.vec3),
        light_le: wp.array(dtype=wp.vec3),
        light_cdf: wp.array(dtype=float),
        light_area: float,
        env: wp.vec3,
        cam_origin: wp.vec3,
        cam_fwd: wp.vec3,
        cam_right: wp.vec3,
        cam_up: wp.vec3,
        tan_half_x: float,
        width: int,
        height: int,
        pix_offset: int,
        s_begin: int,
        s_end: int,
        spp_stride: int,
        seed: int,
        max_depth: int,
        rr_depth: int,
        accum: wp.array(dtype=wp.vec3),
        accum2: wp.array(dtype=wp.vec3),
        bad: wp.array(dtype=int),
        rays: wp.array(dtype=wp.int64),
        pix_span: wp.array(dtype=wp.vec2i),
        pix_cand: wp.uint64,
    ):
        tid = wp.tid()
        pix = pix_offset + tid
        if pix >= width * height:
            return
        px = pix % width
        py = pix // width
        aspect = float(height) / float(width)
        p_env = 0.0
        if wp.static(has_env):
            p_env = 1.0
        if wp.static(both):
            p_env = 0.5
        n_light = light_cdf.shape[0] - 1
        sum_l = wp.vec3(0.0)
        sum_l2 = wp.vec3(0.0)
        n_bad = int(0)
        n_rays = wp.int64(0)
        span = wp.vec2i(0, -1)
        if wp.static(packets):
            span = pix_span[pix]
        for g in range(s_begin, s_end, PACKET):
            n_g = wp.min(PACKET, s_end - g)
            if wp.static(packets):
                if span[1] == 0:
                    # an empty list: every camera ray of the pixel misses, so each sample's
                    # radiance is the environment's (beta 1, MIS weight 1): the path loop's sums,
                    # added in the same order, without drawing the samples' random numbers
                    # (each sample's stream is its own: skipping it shifts no other)
                    if wp.static(has_env):
                        for k in range(n_g):
                            sum_l += env
                            sum_l2 += wp.cw_mul(env, env)
                    n_rays += wp.int64(n_g)
                    continue
            # the camera rays of up to PACKET samples, through uniform points of the pixel (box
            # filter), traced together (wpt's BVH: closest_hit_packet); each sample's random
            # stream continues from its saved state
            # (the arithmetic of the scalar form, (2 (px + u) / width - 1) tan and
            # normalize(fwd + sx right + sy up), done on all lanes at once: the same values)
            rx = _vecp()
            ry = _vecp()
            rngs = _vecpu()
            for k in range(wp.static(PACKET)):
                if k < n_g:
                    key = wp.int64(pix) * wp.int64(spp_stride) + wp.int64(g + k)
                    off = int(key & wp.int64(0x7FFFFFFF)) ^ int(key >> wp.int64(31))
                    rng = wp.rand_init(seed, off)
                    rx[k] = wp.randf(rng)
                    ry[k] = wp.randf(rng)
                    rngs[k] = rng
            sx = (wp.cw_div((_vecp(float(px)) + rx) * 2.0, _vecp(float(width))) - _vecp(1.0)) * tan_half_x
            sy = (_vecp(1.0) - wp.cw_div((_vecp(float(py)) + ry) * 2.0, _vecp(float(height)))) * tan_half_x * aspect
            cdx = _vecp(cam_fwd[0]) + sx * cam_right[0] + sy * cam_up[0]
            cdy = _vecp(cam_fwd[1]) + sx * cam_right[1] + sy * cam_up[1]
            cdz = _vecp(cam_fwd[2]) + sx * cam_right[2] + sy * cam_up[2]
            ln = wp.cw_mul(cdx, cdx) + wp.cw_mul(cdy, cdy) + wp.cw_mul(cdz, cdz)
            for k in range(wp.static(PACKET)):
                ln[k] = wp.sqrt(ln[k])
                if not (ln[k] > 0.0):  # wp.normalize's zero vector
                    cdx[k] = 0.0
                    cdy[k] = 0.0
                    cdz[k] = 0.0
                    ln[k] = 1.0
            cdx = wp.cw_div(cdx, ln)
            cdy = wp.cw_div(cdy, ln)
            cdz = wp.cw_div(cdz, ln)
            pt, pj, ps, pu, pv = camera_hits(acc, cam_origin, cdx, cdy, cdz, n_g, span, pix_cand)
            for k in range(n_g):
                rng = rngs[k]
                ro = cam_origin
                rd = wp.vec3(cdx[k], cdy[k], cdz[k])
                beta = wp.vec3(1.0)
                radiance = wp.vec3(0.0)
                prev_pdf = float(0.0)
                prev_delta = int(1)
                prev_n = wp.vec3(0.0, 0.0, 1.0)
                skip = int(-1)  # an instance the next ray cannot hit (see skip_for)
                for depth in range(max_depth):
                    if depth == 0 and wp.static(packets) and pt[k] != NOT_TRACED:
                        hit = pt[k] >= 0.0
                        qt = pt[k]
                        qface = ps[k]
                        qu = pu[k]
                        qv = pv[k]
                        qinst = pj[k]
                    else:
                        hit, qt, qface, qu, qv, qinst = trace(acc, mesh, ro, rd, 1.0e30, skip)
                    n_rays += wp.int64(1)
                    if not hit:
                        if wp.static(has_env):
                            w = 1.0
                            if prev_delta == 0:
                                lp = p_env * wp.max(wp.dot(prev_n, rd), 0.0) * INV_PI
                                w = _power(prev_pdf, lp)
                            radiance += wp.cw_mul(beta, env) * w
                        break
                    m = material_of(acc, face_mat, qface, qinst)
                    if m < 0:
                        if wp.static(has_area):
                            k = -1 - m
                            cos_l = -wp.dot(light_n[k], rd)
                            if cos_l > 0.0:
                                w = 1.0
                                if prev_delta == 0:
                                    lp = (1.0 - p_env) * qt * qt / (cos_l * light_area)
                                    w = _power(prev_pdf, lp)
                                radiance += wp.cw_mul(beta, light_le[k]) * w
                        break
                    # surface hit: geometry and shading frame
                    p = ro + rd * qt
                    ng = face_shade[qface, 3]
                    nf = ng  # winding orientation, for skip_for
                    ns = wp.normalize(face_shade[qface, 0] * qu + face_shade[qface, 1] * qv
                                      + face_shade[qface, 2] * (1.0 - qu - qv))
                    if wp.dot(ng, rd) > 0.0:
                        ng = -ng
                        ns = -ns
                    if wp.dot(ns, rd) >= 0.0:
                        ns = ng
                    if depth + 1 >= max_depth:
                        break
                    t, b = onb_from_normal(ns)
                    wo = to_local(-rd, t, b, ns)
                    lam_o = lambda_o(wo, mats, m, tab)  # shared by the light and BSDF samples
                    eps = 1.0e-4 * (1.0 + wp.max(wp.abs(p[0]), wp.max(wp.abs(p[1]), wp.abs(p[2]))))
                    # next-event estimation
                    if mat_delta[m] == 0:
                        ul = wp.randf(rng)
                        u1 = wp.randf(rng)
                        u2 = wp.randf(rng)
                        use_env = False
                        if wp.static(has_env):
                            use_env = ul < p_env
                        # the light sample: direction (local wl, world wd), its pdf, the shadow
                        # ray's reach and the radiance it would bring; one shadow ray below
                        ok = False
                        wl = wp.vec3(0.0)
                        wd = wp.vec3(0.0)
                        lpdf = float(0.0)
                        reach = float(0.0)
                        le = wp.vec3(0.0)
                        if use_env:
                            wl = sample_cosine_hemisphere(u1, u2, wo)
                            lpdf = p_env * cosine_hemisphere_pdf(wl)
                            if lpdf > 0.0:
                                wd = to_world(wl, t, b, ns)
                                reach = 1.0e30
                                le = env
                                ok = True
                        else:
                            if wp.static(has_area):
                                # pick an emitting triangle by area, then a uniform point on it
                                uu = ul
                                if wp.static(both):
                                    uu = (ul - p_env) / (1.0 - p_env)
                                uu = wp.min(uu, 0.99999994) * light_cdf[n_light]
                                lo = int(0)
                                hi = n_light
                                while hi - lo > 1:
                                    mid = (lo + hi) // 2
                                    if light_cdf[mid] <= uu:
                                        lo = mid
                                    else:
                                        hi = mid
                                su = wp.sqrt(u1)
                                pl = light_p0[lo] + light_e1[lo] * (1.0 - su) + light_e2[lo] * (u2 * su)
                                d = pl - p
                                dist2 = wp.dot(d, d)
                                dist = wp.sqrt(dist2)
                                wd = d / dist
                                cos_l = -wp.dot(light_n[lo], wd)
                                wl = to_local(wd, t, b, ns)
                                if cos_l > 0.0 and wl[2] > 0.0:
                                    lpdf = (1.0 - p_env) * dist2 / (cos_l * light_area)
                                    reach = dist * 0.999
                                    le = light_le[lo]
                                    ok = True
                        if ok:
                            o = p + ng * wp.where(wp.dot(wd, ng) > 0.0, eps, -eps)
                            n_rays += wp.int64(1)
                            if not occluded(acc, mesh, o, wd, reach, skip_for(acc, qinst, nf, wd)):
                                f, bp = eval_pdf_lo(wo, wl, lam_o, mats, m, tab)
                                radiance += wp.cw_mul(beta, wp.cw_mul(f, le)) * (_power(lpdf, bp) / lpdf)
                    # BSDF sampling
                    u0 = wp.randf(rng)
                    u1b = wp.randf(rng)
                    wi, weight, pdf, delta = sample_lo(wo, u0, u1b, lam_o, mats, m, tab)
                    if pdf <= 0.0 and delta == 0:
                        break
                    beta = wp.cw_mul(beta, weight)
                    prev_pdf = pdf
                    prev_delta = delta
                    prev_n = ns
                    rd = wp.normalize(to_world(wi, t, b, ns))
                    ro = p + ng * wp.where(wp.dot(rd, ng) > 0.0, eps, -eps)
                    skip = skip_for(acc, qinst, nf, rd)
                    if depth + 1 >= rr_depth:
                        qc = wp.min(wp.max(beta[0], wp.max(beta[1], beta[2])), 0.95)
                        if wp.randf(rng) >= qc:
                            break
                        beta = beta / qc
                ok = _finite(radiance[0]) and _finite(radiance[1]) and _finite(radiance[2])
                if ok:
                    sum_l += radiance
                    sum_l2 += wp.cw_mul(radiance, radiance)
                else:
                    n_bad += 1
        accum[pix] = accum[pix] + sum_l
        accum2[pix] = accum2[pix] + sum_l2
        bad[pix] = bad[pix] + n_bad
        rays[pix] = rays[pix] + n_rays
        if s_begin == -1 - _warp.SOURCE_TAG or s_begin == -1 - tag:
            bad[pix] = 0  # never reached: folds the sources and the configuration into the module hash

    # the kernel's own flag leaves the module's functions with adjoints; drop them (compile time)
    path_kernel.module.options["enable_backward"] = False
    return path_kernel


def generated_source(kernel) -> str:
    """The C++ Warp generates for a kernel's module on the CPU (to check what was compiled in)."""
    from warp._src.context import ModuleBuilder

    _warp.init()
    module = kernel.module
    return ModuleBuilder(module, module.options).codegen("cpu")
