"""Validation of the representative scramjet model (MODEL.md, "Validation")."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from altraj.common.atmosphere import G0, GAMMA, LAYER_H_M, atmosphere, geopotential_altitude
from altraj.common.domain import IDX_CD, IDX_CL, IDX_CM, IDX_MDOT, N_Y, Z_NAMES, OutOfDomainError
from altraj.common.vehicle import VEHICLE
from altraj.orchestrator.core.aero import AeroProvider
from altraj.worker.models import gasdynamics as gd
from altraj.worker.models.representative import RepresentativeModel, evaluate_point, model_domain

CAP = VEHICLE.propellant_mass_kg
# (h [m], M) along the example ascent's corridor, 22 km / M5 to 30 km / M8
CORRIDOR = [(22_000.0 + 8_000.0 * t, 5.0 + 3.0 * t) for t in np.linspace(0.0, 1.0, 5)]


def y(h: float, mach: float, alpha: float, delta: float, far: float, m_prop: float) -> np.ndarray:
    return evaluate_point((h, mach, alpha, delta, far, m_prop))


def altitude_at_q(mach: float, q_pa: float) -> float:
    return brentq(lambda h: 0.5 * GAMMA * atmosphere(h).pressure_pa * mach**2 - q_pa, 15e3, 40e3)


@pytest.mark.parametrize(("h", "mach"), CORRIDOR)
def test_lift_rises_with_alpha(h: float, mach: float) -> None:
    for delta, far in itertools.product((-10.0, 5.0), (0.0, 0.03)):
        cl = [y(h, mach, a, delta, far, CAP / 2)[IDX_CL] for a in np.linspace(-4, 10, 15)]
        assert np.all(np.diff(cl) > 0.0)
        assert cl[-1] - cl[0] > 0.1  # ~0.01 per degree, not a flat curve


@pytest.mark.parametrize(("h", "mach"), CORRIDOR)
def test_net_drag_falls_as_fuel_rises(h: float, mach: float) -> None:
    for alpha in (0.0, 3.0, 6.0):
        cd = [y(h, mach, alpha, 0.0, f, CAP / 2)[IDX_CD] for f in np.linspace(0.0, 0.04, 9)]
        assert np.all(np.diff(cd) < 0.0)
        assert cd[0] > 0.0 > cd[6]  # engine-off drag; net thrust at far = 0.03


def test_capture_rises_with_mach_until_full_capture() -> None:
    """At fixed q the captured height rises with M (less spillage) to the lip depth, then
    stays; at fixed altitude mdot_air rises with M. (At fixed q, mdot = 2 q A_c / V falls:
    this inlet's capture grows only ~M^0.6 before the shock reaches the lip.)"""
    for alpha in (0.0, 3.0, 6.0):
        heights = []
        for mach in np.linspace(4.0, 10.0, 25):
            h = altitude_at_q(mach, 50e3)
            air = atmosphere(h)
            mdot = y(h, mach, alpha, 0.0, 0.02, CAP)[IDX_MDOT]
            heights.append(mdot / (air.density_kg_m3 * mach * air.speed_of_sound_m_s))
        heights = np.array(heights) / VEHICLE.span_m
        assert np.all(np.diff(heights) > 0.0)
        assert heights[-1] - heights[-2] < 0.05 * (heights[1] - heights[0])  # plateau
        mdot_h = [y(25e3, m, alpha, 0.0, 0.02, CAP)[IDX_MDOT] for m in np.linspace(4, 10, 13)]
        assert np.all(np.diff(mdot_h) > 0.0)


def test_elevator_trims_everywhere_on_the_corridor() -> None:
    for (h, mach), alpha, far, m_prop in itertools.product(
        CORRIDOR, (0.0, 3.0, 6.0), (0.01, 0.025, 0.035), (0.0, CAP / 2, CAP)
    ):
        cm = [y(h, mach, alpha, d, far, m_prop)[IDX_CM] for d in (-20.0, 0.0, 20.0)]
        assert cm[0] > 0.0 > cm[2]  # positive delta (trailing edge down) pitches nose down
        point = (h, mach, alpha, far, m_prop)
        trim = brentq(lambda d, p=point: y(*p[:3], d, *p[3:])[IDX_CM], -20.0, 20.0)
        assert abs(trim) < 10.0


def test_centre_of_gravity_moves_with_propellant() -> None:
    """Moving the c.g. aft by dx adds dx * C_Z / c to Cm (C_Z the body-normal force)."""
    alpha = 3.0
    empty, full = (y(26e3, 6.5, alpha, 0.0, 0.025, m) for m in (0.0, CAP))
    dx = VEHICLE.cg_m(CAP)[0] - VEHICLE.cg_m(0.0)[0]
    assert dx > 0.0
    a = math.radians(alpha)
    cz = full[IDX_CL] * math.cos(a) + full[IDX_CD] * math.sin(a)
    assert full[IDX_CM] - empty[IDX_CM] == pytest.approx(dx * cz / VEHICLE.mean_chord_m, rel=1e-9)
    np.testing.assert_array_equal(
        full[[IDX_CD, IDX_CL, IDX_MDOT]], empty[[IDX_CD, IDX_CL, IDX_MDOT]]
    )


@pytest.mark.parametrize(
    ("h", "mach", "m_prop"), [(22e3, 5.0, CAP), (26e3, 6.5, 0.6 * CAP), (30e3, 8.0, 0.3 * CAP)]
)
def test_example_ascent_is_flyable(h: float, mach: float, m_prop: float) -> None:
    """Lift = weight and Cm = 0 with alpha 1-6 deg, |delta| < 10 deg, at far = 0.025, and a
    net thrust accelerating by 8-30 m/s^2: Mach 5 -> 8 in 60-120 s."""
    far, mass = 0.025, VEHICLE.dry_mass_kg + m_prop
    air = atmosphere(h)
    qs = 0.5 * air.density_kg_m3 * (mach * air.speed_of_sound_m_s) ** 2 * VEHICLE.reference_area_m2

    def trim(alpha: float) -> float:
        return brentq(lambda d: y(h, mach, alpha, d, far, m_prop)[IDX_CM], -20.0, 20.0)

    alpha = brentq(lambda a: y(h, mach, a, trim(a), far, m_prop)[IDX_CL] * qs - mass * G0, -4, 10)
    delta = trim(alpha)
    out = y(h, mach, alpha, delta, far, m_prop)
    assert 1.0 < alpha < 6.0
    assert abs(delta) < 10.0
    assert 8.0 < -out[IDX_CD] * qs / mass < 30.0
    assert far * out[IDX_MDOT] * 120.0 < CAP  # two minutes of fuel fit in the tank


def test_no_jumps_over_the_domain() -> None:
    """Central differences at two steps agree: first derivatives exist and are bounded.
    (Away from the atmosphere's layer bases, where US76 temperature has kinks.)"""
    dom = model_domain()
    lo, hi = np.asarray(dom.lower), np.asarray(dom.upper)
    rng = np.random.default_rng(1)
    for _ in range(60):
        z = lo + (hi - lo) * rng.uniform(0.01, 0.99, 6)
        if min(abs(geopotential_altitude(z[0]) - b) for b in LAYER_H_M) < 100.0:
            continue
        scale = np.maximum(np.abs(evaluate_point(z)), [0.02, 0.02, 0.005, 10.0])
        for j in range(6):
            grads = []
            for step in (1e-4, 1e-3):
                dz = np.zeros(6)
                dz[j] = step * (hi[j] - lo[j])
                grads.append((evaluate_point(z + dz) - evaluate_point(z - dz)) / (2 * step))
            assert np.all(np.abs(grads[0]) < 50.0 * scale), (Z_NAMES[j], z)
            assert np.all(np.abs(grads[0] - grads[1]) < 1e-2 * scale), (Z_NAMES[j], z)


def test_smooth_across_regime_switches() -> None:
    """Fine sweeps across the capture switch, alpha = 3 deg (upper surface parallel to
    the flow), alpha + delta = 0 (elevator) and far up to just below thermal choking (the
    choking limit itself is a kink, tests/test_engine.py): no kinks."""
    far_choke = RepresentativeModel().engine_state((22e3, 5.0, 3.0, 0.0, 0.0, 300.0)).choking_far
    sweeps = [
        (1, np.linspace(7.0, 10.0, 301), (30e3, None, 3.0, 0.0, 0.02, 300.0)),
        (2, np.linspace(2.9, 3.1, 201), (25e3, 6.0, None, 0.0, 0.02, 300.0)),
        (3, np.linspace(-3.1, -2.9, 201), (25e3, 6.0, 3.0, None, 0.02, 300.0)),
        (4, np.linspace(0.0, 0.98 * far_choke, 401), (22e3, 5.0, 3.0, 0.0, None, 300.0)),
    ]
    for j, grid, base in sweeps:
        out = np.array(
            [evaluate_point(tuple(g if k == j else b for k, b in enumerate(base))) for g in grid]
        )
        second = np.abs(np.diff(out, 2, axis=0))
        first = np.abs(np.diff(out, axis=0))
        assert np.all(second <= 0.05 * first.max(axis=0) + 1e-12), Z_NAMES[j]


@pytest.mark.parametrize(
    ("index", "value"),
    [
        (0, 14_000.0),
        (0, 41_000.0),
        (1, 3.9),
        (2, 10.5),
        (3, -21.0),
        (4, -0.001),
        (4, 0.05),
        (5, CAP + 1.0),
        (1, math.nan),
    ],
)
def test_out_of_domain_names_the_variable(index: int, value: float) -> None:
    z = [26e3, 6.5, 3.0, 0.0, 0.025, 300.0]
    z[index] = value
    with pytest.raises(OutOfDomainError, match=Z_NAMES[index]) as info:
        evaluate_point(z)
    assert info.value.variable == Z_NAMES[index]


def test_provider_interface_and_cost() -> None:
    model = RepresentativeModel(cost_s=0.01)
    assert isinstance(model, AeroProvider)
    z = np.array([[22e3, 5.0, 2.0, 3.0, 0.02, CAP], [30e3, 8.0, 4.0, -2.0, 0.03, 0.0]])
    out = model.evaluate(z)
    assert out.shape == (2, N_Y)
    np.testing.assert_array_equal(out[1], evaluate_point(z[1]))
    np.testing.assert_array_equal(model.pitching_moment(z), out[:, IDX_CM])
    with pytest.raises(ValueError, match="cost_s"):
        RepresentativeModel(cost_s=-1.0)


def theory_ramp_ratio(mach: float, alpha_deg: float) -> float:
    """p2/p1 of the forebody-ramp oblique shock, deflection = ramp angle + alpha."""
    return gd.oblique_shock(mach, VEHICLE.ramp_angle_rad + math.radians(alpha_deg)).pressure_ratio


# Corners of (M, alpha) and mid-corridor points: spillage and full capture, weak and
# strong ramp shocks.
HOOK_POINTS = [
    (h, mach, alpha, delta, 0.02, CAP / 2)
    for (h, mach), alpha, delta in itertools.product(
        [(15_000.0, 4.0), (26_000.0, 6.5), (40_000.0, 10.0)], (-4.0, 3.0, 10.0), (-10.0, 5.0)
    )
]


@pytest.mark.parametrize("z", HOOK_POINTS)
def test_ramp_pressure_hook_with_theory_reproduces_the_model(z: tuple[float, ...]) -> None:
    """The theory's own ramp p2/p1 through the hook gives the model's y (the derived
    shock state is the oblique shock's, to rounding); the module function forwards it."""
    ratio = theory_ramp_ratio(z[1], z[2])
    model = RepresentativeModel()
    np.testing.assert_allclose(
        model.evaluate_point(z, ramp_pressure_ratio=ratio), evaluate_point(z), rtol=1e-10, atol=0
    )
    np.testing.assert_array_equal(
        evaluate_point(z, ramp_pressure_ratio=ratio),
        model.evaluate_point(z, ramp_pressure_ratio=ratio),
    )


@pytest.mark.parametrize("z", HOOK_POINTS)
def test_higher_ramp_pressure_raises_lift_and_nose_up_moment(z: tuple[float, ...]) -> None:
    """1 % more pressure on the lower forebody (ahead of the c.g.) pushes it up: CL and
    the nose-up Cm rise, by a small fraction of their alpha-derivative per degree."""
    base = evaluate_point(z)
    higher = evaluate_point(z, ramp_pressure_ratio=1.01 * theory_ramp_ratio(z[1], z[2]))
    d_cl, d_cm = higher[IDX_CL] - base[IDX_CL], higher[IDX_CM] - base[IDX_CM]
    assert d_cl > 0.0
    assert d_cm > 0.0
    assert d_cl < 0.01  # ~0.01 per degree of alpha (test_lift_rises_with_alpha)


def test_wave_angle_from_pressure_ratio_inverts_the_shock() -> None:
    for mach, theta_deg in itertools.product((4.0, 7.0, 10.0), (2.0, 9.0, 16.0)):
        shock = gd.oblique_shock(mach, math.radians(theta_deg))
        beta = gd.wave_angle_from_pressure_ratio(mach, shock.pressure_ratio)
        assert beta == pytest.approx(shock.beta, rel=1e-13)
    assert gd.wave_angle_from_pressure_ratio(5.0, 1.0) == pytest.approx(math.asin(1 / 5.0))
    normal = 1.0 + 2.0 * GAMMA * (5.0**2 - 1.0) / (GAMMA + 1.0)
    assert gd.wave_angle_from_pressure_ratio(5.0, normal) == pytest.approx(0.5 * math.pi)


@pytest.mark.parametrize("ratio", [0.5, 40.0, math.nan])
def test_ramp_pressure_hook_rejects_impossible_ratios(ratio: float) -> None:
    """Below 1 (an expansion) or above the normal shock's p2/p1 (29 at M 5): ValueError."""
    with pytest.raises(ValueError, match="p2/p1"):
        evaluate_point((25e3, 5.0, 3.0, 0.0, 0.02, CAP / 2), ramp_pressure_ratio=ratio)
