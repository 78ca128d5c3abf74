"""Perfect-gas relations for the representative model: oblique shocks, Prandtl-Meyer
expansions, isentropic flow, Rayleigh flow, Sutherland viscosity.

Scalar pure-Python functions (``math`` only): the model calls them a few dozen times
per evaluation. Angles are in radians, ratios are downstream / upstream, gamma = 1.4
unless given. Sources are cited at each formula:

* [NACA1135] Ames Research Staff, "Equations, tables and charts for compressible
  flow", NACA Report 1135, 1953.
* [Anderson] J. D. Anderson, "Modern Compressible Flow", 3rd ed., McGraw-Hill, 2003.
* [Thompson] M. J. Thompson, "A note on the calculation of oblique shock-wave
  characteristics", J. Aeronaut. Sci. 17(11), 1950 (explicit weak-shock angle);
  the cancellation-free arrangement of its terms is ours (see :func:`weak_shock_angle`).
* [Hall] I. M. Hall, "Inversion of the Prandtl-Meyer relation", Aeronaut. J. 79, 1975.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from altraj.common.atmosphere import GAMMA

SQRT3 = math.sqrt(3.0)
EPS = 2.220446049250313e-16  # double-precision machine epsilon
ATTACHED_FRACTION = 0.9  # beyond this fraction of theta_max the shock angle is continued
TINY_DEFLECTION_RAD = 1e-10  # below it a compression is a Mach wave


# --------------------------------------------------------------------------- smoothing


def soft_cap(x: float, knee: float, limit: float) -> float:
    """x below ``knee``; above it a C^1 exponential approach to ``limit`` (> knee).

    Used only outside the flown envelope, where a limit must be approached without a
    jump (the vacuum Prandtl-Meyer angle, the normal-shock limit of a detached shock);
    it is once differentiable, so it must not sit where a trajectory flies
    (docs/model.md, "Smoothness and regime boundaries").
    """
    if x <= knee:
        return x
    span = limit - knee
    return limit - span * math.exp(-(x - knee) / span)


def smooth_min(a: float, b: float, width: float) -> float:
    """C^infinity approximation of min(a, b); exact to O(width^2 / |a - b|) away from a = b."""
    return 0.5 * (a + b - math.sqrt((a - b) ** 2 + width * width))


# --------------------------------------------------------------------------- isentropic


def temperature_ratio_total(mach: float, g: float = GAMMA) -> float:
    """T_t / T = 1 + (g-1)/2 M^2 [NACA1135]."""
    return 1.0 + 0.5 * (g - 1.0) * mach * mach


def pressure_ratio_total(mach: float, g: float = GAMMA) -> float:
    """p_t / p = (T_t / T)^(g/(g-1)) [NACA1135]."""
    return temperature_ratio_total(mach, g) ** (g / (g - 1.0))


def area_ratio(mach: float, g: float = GAMMA) -> float:
    """A / A* = (1/M) ((2/(g+1)) (1 + (g-1)/2 M^2))^((g+1)/(2(g-1))) [NACA1135]."""
    return (2.0 / (g + 1.0) * temperature_ratio_total(mach, g)) ** (
        0.5 * (g + 1.0) / (g - 1.0)
    ) / mach


def supersonic_mach_from_area_ratio(ratio: float, g: float = GAMMA, tol: float = 1e-14) -> float:
    """Supersonic root M >= 1 of A/A*(M) = ratio >= 1 (inverse of :func:`area_ratio`).

    Newton's method on f(u) = ln(A/A*) - ln(ratio) in u = ln M, with
    df/du = (M^2 - 1) / (1 + (g-1)/2 M^2) [from NACA1135]. The start is the
    smaller of the sonic expansion ln(A/A*) ~ 2 (M - 1)^2 / (g + 1) and the hypersonic
    asymptote A/A* ~ ((g-1)/(g+1))^((g+1)/(2(g-1))) M^(2/(g-1)); 3-6 steps to 1e-14.
    Raises ValueError for ratio < 1.
    """
    if not ratio >= 1.0:
        raise ValueError(f"area ratio must be >= 1, got {ratio}")
    if ratio == 1.0:
        return 1.0
    target = math.log(ratio)
    e = 0.5 * (g + 1.0) / (g - 1.0)
    sonic = 1.0 + math.sqrt(0.5 * (g + 1.0) * target)
    hypersonic = (ratio / ((g - 1.0) / (g + 1.0)) ** e) ** (1.0 / (2.0 * e - 1.0))
    mach = min(sonic, hypersonic)
    for _ in range(30):
        residual = math.log(area_ratio(mach, g)) - target
        if abs(residual) <= 4.0 * EPS * max(1.0, target):  # rounding level (near M = 1)
            return mach
        step = residual * temperature_ratio_total(mach, g) / (mach * mach - 1.0)
        mach = max(mach * math.exp(-step), 0.5 * (1.0 + mach))  # never cross M = 1
        if abs(step) < tol:
            return mach
    raise RuntimeError(f"area-Mach inversion did not converge for A/A* = {ratio}")


# --------------------------------------------------------------------------- oblique shock


class ShockState(NamedTuple):
    """Flow behind an oblique shock: wave angle [rad], p2/p1, rho2/rho1, T2/T1, M2."""

    beta: float
    pressure_ratio: float
    density_ratio: float
    temperature_ratio: float
    mach: float


def deflection_from_wave_angle(mach: float, beta: float, g: float = GAMMA) -> float:
    """theta(beta, M): tan theta = 2 cot b (M^2 sin^2 b - 1) / (M^2 (g + cos 2b) + 2)
    [NACA1135; Anderson ch. 4]."""
    num = 2.0 * (mach * mach * math.sin(beta) ** 2 - 1.0) / math.tan(beta)
    return math.atan(num / (mach * mach * (g + math.cos(2.0 * beta)) + 2.0))


def _deflection_slope(mach: float, beta: float, g: float = GAMMA) -> float:
    """d theta / d beta at fixed M, by differentiating :func:`deflection_from_wave_angle`."""
    m2 = mach * mach
    num = m2 * math.sin(beta) ** 2 - 1.0
    den = m2 * (g + math.cos(2.0 * beta)) + 2.0
    cot = 1.0 / math.tan(beta)
    f = 2.0 * cot * num / den
    dnum = m2 * math.sin(2.0 * beta)
    dden = -2.0 * m2 * math.sin(2.0 * beta)
    df = 2.0 * (-(cot * cot + 1.0) * num / den + cot * (dnum * den - num * dden) / (den * den))
    return df / (1.0 + f * f)


def max_wave_angle(mach: float, g: float = GAMMA) -> float:
    """Wave angle at detachment (maximum deflection) [NACA1135]:
    sin^2 b_max = ((g+1) M^2/4 - 1 + sqrt((g+1)(1 + (g-1) M^2/2 + (g+1) M^4/16))) / (g M^2).
    """
    m2 = mach * mach
    root = math.sqrt((g + 1.0) * (1.0 + 0.5 * (g - 1.0) * m2 + (g + 1.0) * m2 * m2 / 16.0))
    return math.asin(math.sqrt((0.25 * (g + 1.0) * m2 - 1.0 + root) / (g * m2)))


def max_deflection(mach: float, g: float = GAMMA) -> float:
    """Largest deflection with an attached oblique shock, theta_max(M) [rad]."""
    return deflection_from_wave_angle(mach, max_wave_angle(mach, g), g)


def weak_shock_angle(mach: float, theta: float, g: float = GAMMA) -> float:
    """Weak-solution wave angle beta [rad] for deflection 0 <= theta <= theta_max, explicit.

    [Thompson 1950]: with a = 1 + (g-1)/2 M^2, B = M^2 - 1,
    lam = sqrt(B^2 - 3 a (1 + (g+1)/2 M^2) tan^2 th),
    chi = (B^3 - 9 a (a + (g+1)/4 M^4) tan^2 th) / lam^3,
    tan b = (B + 2 lam cos((4 pi + acos chi)/3)) / (3 a tan th).
    For small theta the numerator is a difference of O(1) terms that is O(theta); we
    write it as B (1 - s) + 2 lam sin^2(phi/6) + sqrt(3) lam sin(phi/3), with
    lam = B s, phi = acos chi, and 1 - chi = tan^2 th (c2 - B c1 (s^2+s+1)/(1+s)) / lam^3
    (c1, c2 the coefficients of tan^2 th above), which is the same expression without the
    cancellation. Raises ValueError beyond detachment (chi < -1).
    """
    m2 = mach * mach
    b = m2 - 1.0
    t = math.tan(theta)
    if t < TINY_DEFLECTION_RAD:
        return math.asin(1.0 / mach)  # Mach wave
    t2 = t * t
    a = 1.0 + 0.5 * (g - 1.0) * m2
    c1 = 3.0 * a * (1.0 + 0.5 * (g + 1.0) * m2)
    c2 = 9.0 * a * (a + 0.25 * (g + 1.0) * m2 * m2)
    s2 = 1.0 - c1 * t2 / (b * b)
    one_minus_chi = 3.0  # lam^2 <= 0 lies beyond detachment
    if s2 > 0.0:
        s = math.sqrt(s2)
        lam = b * s
        one_minus_chi = t2 * (c2 - b * c1 * (s2 + s + 1.0) / (1.0 + s)) / lam**3
    if not one_minus_chi <= 2.0:
        raise ValueError(
            f"no attached shock: deflection {math.degrees(theta):.3f} deg exceeds "
            f"theta_max = {math.degrees(max_deflection(mach, g)):.3f} deg at M = {mach}"
        )
    phi = 2.0 * math.asin(math.sqrt(0.5 * one_minus_chi))
    num = c1 * t2 / (b * (1.0 + s)) + 2.0 * lam * math.sin(phi / 6.0) ** 2
    num += SQRT3 * lam * math.sin(phi / 3.0)
    return math.atan(num / (3.0 * a * t))


def shock_state_from_wave_angle(mach: float, beta: float, g: float = GAMMA) -> ShockState:
    """Rankine-Hugoniot jump across a wave at angle beta [NACA1135].

    Mn = M sin b; p2/p1 = 1 + 2g (Mn^2 - 1)/(g+1); rho2/rho1 = (g+1) Mn^2 / ((g-1) Mn^2 + 2).
    M2 from the conserved tangential velocity: V2^2 / V1^2 = cos^2 b + sin^2 b / (rho2/rho1)^2,
    M2 = M (V2/V1) / sqrt(T2/T1); this equals Mn2 / sin(b - th) for an attached shock and
    stays defined for the continued wave angle beyond detachment.
    """
    sb = math.sin(beta)
    mn2 = (mach * sb) ** 2
    p21 = 1.0 + 2.0 * g * (mn2 - 1.0) / (g + 1.0)
    r21 = (g + 1.0) * mn2 / ((g - 1.0) * mn2 + 2.0)
    t21 = p21 / r21
    v21 = math.sqrt(math.cos(beta) ** 2 + (sb / r21) ** 2)
    return ShockState(beta, p21, r21, t21, mach * v21 / math.sqrt(t21))


def wave_angle_from_pressure_ratio(mach: float, pressure_ratio: float, g: float = GAMMA) -> float:
    """Wave angle beta [rad] of the shock with static pressure jump p2/p1 at upstream Mach M.

    The inverse of the normal-component jump p2/p1 = 1 + 2g (Mn^2 - 1)/(g+1) [NACA1135]:
    Mn^2 = 1 + (g+1)/(2g) (p2/p1 - 1), beta = asin(Mn / M). Raises ValueError unless
    1 <= p2/p1 <= the normal shock's (Mach wave to normal shock).
    """
    mn = math.sqrt(max(0.0, 1.0 + 0.5 * (g + 1.0) / g * (pressure_ratio - 1.0)))
    if not (pressure_ratio >= 1.0 and mn <= mach):
        raise ValueError(
            f"no shock at M = {mach} has p2/p1 = {pressure_ratio}: it must lie in "
            f"[1, {1.0 + 2.0 * g * (mach * mach - 1.0) / (g + 1.0):.6g}]"
        )
    return math.asin(mn / mach)


def oblique_shock(mach: float, theta: float, g: float = GAMMA) -> ShockState:
    """Flow behind a compression of deflection theta >= 0 [rad] at upstream Mach M > 1.

    Weak attached solution up to theta_s = ATTACHED_FRACTION * theta_max. Beyond
    theta_s (near and past detachment) the wave angle is continued C^1 in theta, along
    its tangent at theta_s, soft-capped at 90 deg: the jump tends to a normal shock, the
    detached-shock stagnation limit. This keeps surface pressures finite and smooth
    everywhere; the representative model's domain never reaches theta_s.
    """
    theta_s = ATTACHED_FRACTION * max_deflection(mach, g)
    if theta <= theta_s:
        return shock_state_from_wave_angle(mach, weak_shock_angle(mach, theta, g), g)
    beta_s = weak_shock_angle(mach, theta_s, g)
    beta_lin = beta_s + (theta - theta_s) / _deflection_slope(mach, beta_s, g)
    return shock_state_from_wave_angle(mach, soft_cap(beta_lin, beta_s, 0.5 * math.pi), g)


# --------------------------------------------------------------------------- Prandtl-Meyer


def prandtl_meyer(mach: float, g: float = GAMMA) -> float:
    """nu(M) = sqrt((g+1)/(g-1)) atan sqrt((g-1)(M^2-1)/(g+1)) - atan sqrt(M^2-1) [rad]
    [NACA1135]."""
    k = (g + 1.0) / (g - 1.0)
    b = math.sqrt(mach * mach - 1.0)
    return math.sqrt(k) * math.atan(b / math.sqrt(k)) - math.atan(b)


def prandtl_meyer_max(g: float = GAMMA) -> float:
    """nu(inf) = pi/2 (sqrt((g+1)/(g-1)) - 1), the expansion to vacuum [rad]."""
    return 0.5 * math.pi * (math.sqrt((g + 1.0) / (g - 1.0)) - 1.0)


NU_MAX = prandtl_meyer_max()


def _prandtl_meyer_slope(mach: float, g: float = GAMMA) -> float:
    """d nu / d M = sqrt(M^2 - 1) / (M (1 + (g-1)/2 M^2))."""
    return math.sqrt(mach * mach - 1.0) / (mach * temperature_ratio_total(mach, g))


def inverse_prandtl_meyer(nu: float) -> float:
    """M(nu) for gamma = 1.4, 0 <= nu < nu_max [rad].

    [Hall 1975]: y = (nu / nu_inf)^(2/3),
    M = (1 + 1.3604 y + 0.0962 y^2 - 0.5127 y^3) / (1 - 0.6722 y - 0.3278 y^2)
    (about 0.05 % in M), polished by two Newton steps on nu(M) - nu.
    """
    if not 0.0 <= nu < NU_MAX:
        raise ValueError(f"Prandtl-Meyer angle must be in [0, {NU_MAX:.6f}) rad, got {nu}")
    if nu == 0.0:
        return 1.0
    y = (nu / NU_MAX) ** (2.0 / 3.0)
    mach = (1.0 + y * (1.3604 + y * (0.0962 - 0.5127 * y))) / (1.0 - y * (0.6722 + 0.3278 * y))
    for _ in range(2):
        mach -= (prandtl_meyer(mach) - nu) / _prandtl_meyer_slope(mach)
    return mach


# Expansions are soft-capped short of the vacuum limit (the pressure there is ~1e-9 p1).
NU_KNEE = 0.90 * NU_MAX
NU_LIMIT = 0.97 * NU_MAX


def expansion_mach(mach: float, theta: float) -> float:
    """Mach number after a Prandtl-Meyer expansion by theta >= 0 [rad] (gamma = 1.4)."""
    return inverse_prandtl_meyer(soft_cap(prandtl_meyer(mach) + theta, NU_KNEE, NU_LIMIT))


# --------------------------------------------------------------------------- surfaces


class SurfaceFlow(NamedTuple):
    """Inviscid edge state on a surface panel relative to the upstream flow:
    p/p1, T/T1 and the edge Mach number."""

    pressure_ratio: float
    temperature_ratio: float
    mach: float


def surface_flow(mach: float, theta: float, g: float = GAMMA) -> SurfaceFlow:
    """Shock-expansion state on a panel inclined by theta [rad] into (> 0) or away from
    (< 0) the upstream flow of Mach M: oblique shock for compressions, isentropic
    Prandtl-Meyer expansion otherwise [Anderson ch. 4]. Both branches have the
    same value and slope dp/dtheta = g M^2 / sqrt(M^2 - 1) at theta = 0."""
    if theta > 0.0:
        s = oblique_shock(mach, theta, g)
        return SurfaceFlow(s.pressure_ratio, s.temperature_ratio, s.mach)
    m2 = expansion_mach(mach, -theta)
    t21 = temperature_ratio_total(mach, g) / temperature_ratio_total(m2, g)
    return SurfaceFlow(t21 ** (g / (g - 1.0)), t21, m2)


# --------------------------------------------------------------------------- Rayleigh


def rayleigh_total_temperature_ratio(mach: float, g: float = GAMMA) -> float:
    """Tt/Tt* = 2 (g+1) M^2 (1 + (g-1)/2 M^2) / (1 + g M^2)^2 [NACA1135]."""
    m2 = mach * mach
    return 2.0 * (g + 1.0) * m2 * temperature_ratio_total(mach, g) / (1.0 + g * m2) ** 2


def rayleigh_pressure_ratio(mach: float, g: float = GAMMA) -> float:
    """p/p* = (1 + g) / (1 + g M^2) [NACA1135]."""
    return (1.0 + g) / (1.0 + g * mach * mach)


def rayleigh_temperature_ratio(mach: float, g: float = GAMMA) -> float:
    """T/T* = M^2 (1 + g)^2 / (1 + g M^2)^2 [NACA1135]."""
    return (mach * rayleigh_pressure_ratio(mach, g)) ** 2


def rayleigh_supersonic_mach(tt_ratio: float, g: float = GAMMA) -> float:
    """Supersonic M with Tt/Tt*(M) = r, (g^2 - 1)/g^2 < r <= 1, in closed form.

    Tt/Tt* = r is a quadratic in X = M^2 whose discriminant is 4 (g+1)^2 (1 - r); the
    larger root, written without cancellation, is
    X = r / ((g + 1 - g r) - (g + 1) sqrt(1 - r)).
    """
    r_inf = (g * g - 1.0) / (g * g)
    if not r_inf < tt_ratio <= 1.0 + 4.0 * EPS:  # Tt/Tt*(M = 1) may round to 1 + eps
        raise ValueError(
            f"supersonic Rayleigh flow needs {r_inf:.4f} < Tt/Tt* <= 1, got {tt_ratio}"
        )
    den = (g + 1.0 - g * tt_ratio) - (g + 1.0) * math.sqrt(max(0.0, 1.0 - tt_ratio))
    return math.sqrt(tt_ratio / den)


# --------------------------------------------------------------------------- viscosity


def sutherland_viscosity(temperature_k: float) -> float:
    """mu = 1.458e-6 T^1.5 / (T + 110.4) [Pa s] (Sutherland's law, as in US76)."""
    return 1.458e-6 * temperature_k**1.5 / (temperature_k + 110.4)
