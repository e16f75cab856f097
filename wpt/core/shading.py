"""Shared ``@wp.func`` maths in the local shading frame, generic over float32 and float64.

Conventions (pbrt-v4 names, snake case): the shading normal is +z; ``wo`` points towards the
camera (outgoing), ``wi`` towards the light (incident, the sampled direction), ``wm`` is the
microfacet normal (half vector). Mitsuba 3 uses ``wi``/``wo`` the other way round.

Every function here takes its float type from its arguments (``typing.Any``), so the same code
runs in float32 (the renderer) and float64 (reports and tests); see ``wpt.core.runner``.
"""

from typing import Any

import warp as wp

from wpt.names import DELTA_ALPHA  # noqa: F401 (the kernels' name for it)

PI = 3.14159265358979323846
INV_PI = 0.31830988618379067154
SQRT_PI_INV = 0.56418958354775628695  # 1/sqrt(pi)

#: Smallest alpha used by rough (non-delta) lobes (pbrt-v4 and Mitsuba 3 clamp to 1e-4).
MIN_ALPHA = 1.0e-4
#: Random numbers are clamped to at most 1 - 2^-24 before log(1 - u) and 1/(1 - u) forms (written
#: exactly: 0.99999994 rounds to 1 - 2^-24 in float32 but is 1 - 6e-8 in float64).
ONE_MINUS_EPS = 1.0 - 2.0**-24
#: Largest Smith Lambda returned (grazing directions): finite so G2 = 1/(1 + L + L) never sees inf.
LAMBDA_MAX = 1.0e30


@wp.func
def sin2_theta(w: Any):
    """sin^2 theta from x^2 + y^2 (accurate near the pole, unlike 1 - cos^2)."""
    return w[0] * w[0] + w[1] * w[1]


@wp.func
def tan2_theta(w: Any):
    """tan^2 theta = (x^2 + y^2) / z^2; callers must handle z == 0 (returns +inf there)."""
    s2 = sin2_theta(w)
    c2 = w[2] * w[2]
    if c2 == type(c2)(0.0):  # guard: tan2-horizon
        return type(c2)(3.0e38)
    return s2 / c2


@wp.func
def safe_sqrt(x: Any):
    return wp.sqrt(wp.max(x, type(x)(0.0)))  # guard: safe-sqrt


@wp.func
def log1p_(x: Any):
    """log(1 + x) without cancellation for small x (Warp has no log1p builtin)."""
    one = type(x)(1.0)
    u = one + x
    if u == one:  # guard: log1p-small
        return x
    return wp.log(u) * x / (u - one)


@wp.func
def expm1_(x: Any):
    """exp(x) - 1 without cancellation for small x (Kahan's trick)."""
    one = type(x)(1.0)
    u = wp.exp(x)
    if u == one:  # guard: expm1-small
        return x
    um1 = u - one
    if um1 == -one:  # guard: expm1-minus-one
        return -one
    return um1 * x / wp.log(u)


@wp.func
def erfinv_(x: wp.float32):
    """erfinv in float32: Giles 2010 ("Approximating the erfinv function", GPU Computing Gems
    Jade), his single-precision polynomials in w = -ln((1 - x)(1 + x)). Warp's CPU erfinv
    evaluates a float64 rational (Cephes ndtri), costlier than float32 polynomials; the Beckmann
    visible-slope inversion calls erfinv several times per sample. Relative error below 3e-7
    (2-4 ulp) on |x| <= 1 - 5 2^-24 (tests/test_ndf.py)."""
    w = -wp.log((1.0 - x) * (1.0 + x))
    p = float(0.0)
    if w < 5.0:
        w = w - 2.5
        p = 2.81022636e-08
        p = 3.43273939e-07 + p * w
        p = -3.5233877e-06 + p * w
        p = -4.39150654e-06 + p * w
        p = 0.00021858087 + p * w
        p = -0.00125372503 + p * w
        p = -0.00417768164 + p * w
        p = 0.246640727 + p * w
        p = 1.50140941 + p * w
    else:
        w = wp.sqrt(w) - 3.0
        p = -0.000200214257
        p = 0.000100950558 + p * w
        p = 0.00134934322 + p * w
        p = -0.00367342844 + p * w
        p = 0.00573950773 + p * w
        p = -0.0076224613 + p * w
        p = 0.00943887047 + p * w
        p = 1.00167406 + p * w
        p = 2.83297682 + p * w
    return p * x


@wp.func
def erfinv_(x: wp.float64):  # noqa: F811 (a Warp overload, chosen by the argument's type)
    """erfinv in float64: Warp's own (exact to float64 rounding)."""
    return wp.erfinv(x)


@wp.func
def reflect(wo: Any, wm: Any):
    """Mirror ``wo`` about ``wm``: 2 (wo.wm) wm - wo."""
    return type(wo[0])(2.0) * wp.dot(wo, wm) * wm - wo


@wp.func
def safe_normalize(v: Any):
    """normalize(v), or +z for a zero vector (degenerate half vectors)."""
    l2 = wp.dot(v, v)
    if l2 > type(l2)(0.0):  # guard: safe-normalize-zero
        return v / wp.sqrt(l2)
    return type(v)(type(l2)(0.0), type(l2)(0.0), type(l2)(1.0))


@wp.func
def half_vector(wo: Any, wi: Any):
    """Normalized wo + wi, flipped to the upper hemisphere; zero vector when wo == -wi."""
    h = wo + wi
    l2 = wp.dot(h, h)
    zero = type(l2)(0.0)
    if l2 == zero:  # guard: half-vector-zero
        return type(wo)(zero, zero, zero)
    h = h / wp.sqrt(l2)
    if h[2] < zero:  # guard: half-vector-flip
        h = -h
    return h


@wp.func
def onb_from_normal(n: wp.vec3):
    """Tangent frame (t, b) for a unit normal (Duff et al. 2017, "Building an orthonormal basis, revisited")."""
    sign = wp.where(n[2] >= 0.0, 1.0, -1.0)  # guard: onb-sign
    a = -1.0 / (sign + n[2])
    b = n[0] * n[1] * a
    t = wp.vec3(1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0])
    bt = wp.vec3(b, sign + n[1] * n[1] * a, -n[1])
    return t, bt


@wp.func
def to_local(v: wp.vec3, t: wp.vec3, b: wp.vec3, n: wp.vec3):
    return wp.vec3(wp.dot(v, t), wp.dot(v, b), wp.dot(v, n))


@wp.func
def to_world(v: wp.vec3, t: wp.vec3, b: wp.vec3, n: wp.vec3):
    return v[0] * t + v[1] * b + v[2] * n


# ---------------------------------------------------------------------------------------------
# Fresnel


@wp.func
def fresnel_conductor(cos_i: Any, eta: Any, k: Any):
    """Exact unpolarized Fresnel reflectance of a conductor with complex IOR eta + i k.

    Standard closed form for an interface from a dielectric of index 1 (pbrt-v3's
    ``FrConductor``, written for one wavelength; Mitsuba 3 ``fresnel_conductor``).
    """
    one = type(cos_i)(1.0)
    two = type(cos_i)(2.0)
    c = wp.clamp(cos_i, type(cos_i)(0.0), one)  # guard: fresnel-conductor-clamp
    c2 = c * c
    s2 = one - c2
    e2 = eta * eta
    k2 = k * k
    t0 = e2 - k2 - s2
    a2b2 = wp.sqrt(t0 * t0 + type(cos_i)(4.0) * e2 * k2)
    t1 = a2b2 + c2
    a = safe_sqrt(type(cos_i)(0.5) * (a2b2 + t0))  # guard: fresnel-conductor-sqrt
    t2 = two * c * a
    rs = (t1 - t2) / (t1 + t2)
    t3 = c2 * a2b2 + s2 * s2
    t4 = t2 * s2
    rp = rs * (t3 - t4) / (t3 + t4)
    return type(cos_i)(0.5) * (rp + rs)


@wp.func
def fresnel_conductor3(cos_i: Any, eta: Any, k: Any):
    """Conductor Fresnel per RGB channel (eta, k are 3-vectors)."""
    return type(eta)(
        fresnel_conductor(cos_i, eta[0], k[0]),
        fresnel_conductor(cos_i, eta[1], k[1]),
        fresnel_conductor(cos_i, eta[2], k[2]),
    )


@wp.func
def fresnel_dielectric(cos_i: Any, eta: Any):
    """Unpolarized Fresnel reflectance of a smooth dielectric interface, light arriving from the
    side of index 1 onto index ``eta`` (cos_i > 0); total internal reflection gives 1."""
    one = type(cos_i)(1.0)
    zero = type(cos_i)(0.0)
    c = wp.clamp(cos_i, -one, one)  # guard: fresnel-dielectric-clamp
    e = eta
    if c < zero:
        e = one / eta
        c = -c
    s2_t = (one - c * c) / (e * e)
    if s2_t >= one:  # guard: fresnel-dielectric-tir
        return one
    ct = wp.sqrt(one - s2_t)
    r_par = (e * c - ct) / (e * c + ct)
    r_perp = (c - e * ct) / (c + e * ct)
    return type(cos_i)(0.5) * (r_par * r_par + r_perp * r_perp)


@wp.func
def fresnel_schlick(cos_i: Any, f0: Any):
    """Schlick's approximation F0 + (1 - F0)(1 - cos)^5 (f0 scalar or vector)."""
    one = type(cos_i)(1.0)
    m = wp.clamp(one - cos_i, type(cos_i)(0.0), one)  # guard: fresnel-schlick-clamp
    m2 = m * m
    return f0 + (type(f0)(one) - f0) * (m2 * m2 * m)


# ---------------------------------------------------------------------------------------------
# Hemisphere samplers (baselines for convergence studies)


@wp.func
def _cos_sin_quarter(a: wp.float32):
    """(cos a, sin a) for |a| <= pi/4 in float32, inline (no libm sincosf call): the minimax
    polynomials of Cephes' sinf/cosf on that interval (Moshier 1989), within 2 ulp
    (tests/test_ndf.py)."""
    z = a * a
    s = a + a * z * (wp.float32(-1.6666654611e-1) + z * (wp.float32(8.3321608736e-3) + z * wp.float32(-1.9515295891e-4)))
    c = (wp.float32(1.0) - wp.float32(0.5) * z) + z * z * (wp.float32(4.166664568298827e-2) + z * (
        wp.float32(-1.388731625493765e-3) + z * wp.float32(2.443315711809948e-5)))
    return c, s


@wp.func
def _cos_sin_quarter(a: wp.float64):  # noqa: F811 (a Warp overload, chosen by the argument's type)
    """(cos a, sin a) in float64 (libm)."""
    return wp.cos(a), wp.sin(a)


@wp.func
def sample_cosine_hemisphere(u1: Any, u2: Any, like: Any):
    """Cosine-weighted hemisphere direction (Malley's method on the concentric disk); ``like`` gives the vector type."""
    one = type(u1)(1.0)
    zero = type(u1)(0.0)
    ox = type(u1)(2.0) * u1 - one
    oy = type(u1)(2.0) * u2 - one
    dx = zero
    dy = zero
    if ox != zero or oy != zero:  # guard: cosine-origin
        # the disk angle is a in [-pi/4, pi/4] (|ox| > |oy|) or pi/2 - a: cos and sin of a only
        if wp.abs(ox) > wp.abs(oy):
            c, s = _cos_sin_quarter(type(u1)(PI / 4.0) * (oy / ox))
            dx = ox * c
            dy = ox * s
        else:
            c, s = _cos_sin_quarter(type(u1)(PI / 4.0) * (ox / oy))
            dx = oy * s
            dy = oy * c
    z = safe_sqrt(one - dx * dx - dy * dy)  # guard: cosine-z
    return type(like)(dx, dy, z)


@wp.func
def cosine_hemisphere_pdf(w: Any):
    return wp.max(w[2], type(w[2])(0.0)) * type(w[2])(INV_PI)  # guard: cosine-pdf-below


@wp.func
def sample_uniform_hemisphere(u1: Any, u2: Any, like: Any):
    z = u1
    r = safe_sqrt(type(u1)(1.0) - z * z)  # guard: uniform-r
    phi = type(u1)(2.0 * PI) * u2
    return type(like)(r * wp.cos(phi), r * wp.sin(phi), z)


@wp.func
def uniform_hemisphere_pdf(w: Any):
    if w[2] > type(w[2])(0.0):  # guard: uniform-pdf-below
        return type(w[2])(0.5 * INV_PI)
    return type(w[2])(0.0)
