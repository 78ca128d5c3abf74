"""The trimmed 3-DOF dynamics against closed forms and invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from toy_scenario import TOY_CONFIG

from altraj.common.atmosphere import atmosphere
from altraj.common.domain import IDX_DELTA
from altraj.orchestrator.config import InitialState, StudyConfig
from altraj.orchestrator.core.aero import CountingProvider, FunctionProvider
from altraj.orchestrator.core.dynamics import (
    MU_EARTH_M3_S2,
    R_EARTH_M,
    TrimmedDynamics,
    initial_state,
)
from altraj.orchestrator.core.rk45 import integrate
from altraj.orchestrator.core.trim import TrimError

CONFIG = TOY_CONFIG
DRY = CONFIG.vehicle.dry_mass_kg
AREA = CONFIG.vehicle.reference_area_m2


def toy_aero(cd=0.0, cl=0.0, mdot=0.0, cm0=0.002):
    """Constant CD, CL, mdot_air; Cm = cm0 + 0.001 (alpha - 3) - 0.0015 delta, so the
    trimmed delta is (cm0 + 0.001 (alpha - 3)) / 0.0015."""

    def f(z):
        n = len(z)
        cm = cm0 + 0.001 * (z[:, 2] - 3.0) - 0.0015 * z[:, 3]
        return np.column_stack([np.full(n, cd), np.full(n, cl), cm, np.full(n, mdot)])

    return CountingProvider(FunctionProvider(f))


def vacuum(h):
    """No air, at any altitude, for the force-free cases (a only sets the Mach number)."""
    return 250.0, 0.0, 0.0, 300.0


def state(h=22_000.0, v=1500.0, gamma_deg=1.0, m=DRY + 100.0):
    return np.array([R_EARTH_M + h, v, math.radians(gamma_deg), m, 0.0])


def energy(x):
    """Specific mechanical energy v^2/2 - mu/r [J/kg]."""
    return 0.5 * x[..., 1] ** 2 - MU_EARTH_M3_S2 / x[..., 0]


def fly(dynamics, x0, t_final, atol_factor=1.0):
    """Integrate tightly: rtol 1e-10 and the config's atol times ``atol_factor``."""
    atol = atol_factor * np.asarray(CONFIG.integrator.atol)
    sol = integrate(dynamics.rhs, 0.0, x0, t_final, rtol=1e-10, atol=atol)
    assert sol.status == "finished"
    return sol


def test_circular_orbit_stays_circular():
    """No aero force, gamma = 0 at v = sqrt(mu / r): r, v, gamma constant and the
    ground track advances at R_E v / r (closed form)."""
    r0 = R_EARTH_M + 22_000.0
    v0 = math.sqrt(MU_EARTH_M3_S2 / r0)
    x0 = np.array([r0, v0, 0.0, DRY + 100.0, 0.0])
    dyn = TrimmedDynamics(CONFIG, toy_aero(), vacuum)
    xdot, _ = dyn.rhs(0.0, x0)
    assert xdot[0] == 0.0 and abs(xdot[1]) == 0.0 and abs(xdot[2]) < 1e-18
    sol = fly(dyn, x0, 2000.0)
    np.testing.assert_allclose(sol.y[:, 0], r0, rtol=1e-11)
    np.testing.assert_allclose(sol.y[:, 1], v0, rtol=1e-11)
    np.testing.assert_allclose(sol.y[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(sol.y[:, 4], R_EARTH_M * v0 / r0 * sol.t, rtol=1e-10, atol=1e-6)


def test_keplerian_arc_conserves_energy_and_angular_momentum():
    """Without aero forces, v^2/2 - mu/r and r v cos(gamma) are invariants."""
    x0 = state(h=30_000.0, v=7000.0, gamma_deg=8.0)
    sol = fly(TrimmedDynamics(CONFIG, toy_aero(), vacuum), x0, 600.0, atol_factor=1e-4)
    h_ang = sol.y[:, 0] * sol.y[:, 1] * np.cos(sol.y[:, 2])
    np.testing.assert_allclose(energy(sol.y), energy(x0), rtol=1e-11)
    np.testing.assert_allclose(h_ang, h_ang[0], rtol=1e-11)
    assert sol.y[-1, 2] < x0[2]  # the arc bends over: gravity is there


@pytest.mark.parametrize("cl", [0.0, 0.05])
@pytest.mark.parametrize("gamma_deg", [-10.0, 0.0, 3.0])
def test_energy_rate_is_minus_drag_power(cl, gamma_deg):
    """d/dt (v^2/2 - mu/r) = -D v / m; lift does no work."""
    cd = 0.03
    x = state(gamma_deg=gamma_deg)
    xdot, _ = TrimmedDynamics(CONFIG, toy_aero(cd=cd, cl=cl)).rhs(5.0, x)
    r, v, _, m, _ = x
    rate = v * xdot[1] + MU_EARTH_M3_S2 / r**2 * xdot[0]
    rho = atmosphere(r - R_EARTH_M)[2]
    drag = 0.5 * rho * v**2 * AREA * cd
    assert rate == pytest.approx(-drag * v / m, rel=1e-12)


def test_lift_turns_the_velocity():
    """gamma' = L / (m v) - (g / v - v / r) cos(gamma)."""
    x = state(gamma_deg=2.0)
    r, v, gamma, m, _ = x
    xdot, _ = TrimmedDynamics(CONFIG, toy_aero(cl=0.04)).rhs(0.0, x)
    lift = 0.5 * atmosphere(r - R_EARTH_M)[2] * v**2 * AREA * 0.04
    g = MU_EARTH_M3_S2 / r**2
    assert xdot[2] == pytest.approx(lift / (m * v) - (g / v - v / r) * math.cos(gamma), rel=1e-12)


def test_mass_flow_integrates_to_far_times_mdot_times_t():
    dyn = TrimmedDynamics(CONFIG, toy_aero(mdot=20.0), vacuum)
    x0 = state(m=DRY + 150.0)
    sol = fly(dyn, x0, 100.0)
    far = CONFIG.control.far[0]  # constant in the default law
    np.testing.assert_allclose(sol.y[:, 3], x0[3] - far * 20.0 * sol.t, rtol=1e-12)


def test_z_is_the_aero_input_with_the_trimmed_elevator():
    prov = toy_aero(cd=0.01, cl=0.03)
    dyn = TrimmedDynamics(CONFIG, prov)
    x = state(h=25_000.0, v=1800.0, gamma_deg=1.5, m=DRY + 80.0)
    t = 40.0  # pitch table: 4.0 deg at 20 s, 3.0 at 60 s -> 3.5 deg
    _, z = dyn.rhs(t, x)
    alpha = 3.5 - 1.5
    assert z[0] == pytest.approx(25_000.0, abs=1e-8)
    assert z[1] == pytest.approx(1800.0 / atmosphere(25_000.0)[3], rel=1e-14)
    assert z[2] == pytest.approx(alpha, abs=1e-12)
    assert z[IDX_DELTA] == pytest.approx((0.002 + 0.001 * (alpha - 3.0)) / 0.0015, abs=1e-7)
    assert z[4] == CONFIG.control.far[0]
    assert z[5] == pytest.approx(80.0, abs=1e-9)
    assert dyn.trim_state.delta_deg == z[IDX_DELTA]


def test_counts_rhs_and_aero_calls():
    prov = toy_aero(cd=0.01, cl=0.03)
    dyn = TrimmedDynamics(CONFIG, prov)
    x = state()
    for k in range(10):
        dyn.rhs(0.1 * k, x)
    assert dyn.rhs_evaluations == 10
    assert prov.calls == dyn.trim_state.evaluations
    assert 2 * 10 <= prov.calls <= 3 * 10 + 4  # warm trims: Cm rows + one full row


def test_inputs_are_clamped_onto_the_domain():
    """An RK stage overshooting the boundary sees the aero of the boundary."""
    seen = []

    def f(z):
        seen.append(z.copy())
        return toy_aero(cl=0.03).inner.function(z)

    dyn = TrimmedDynamics(CONFIG, FunctionProvider(f))
    _, z = dyn.rhs(0.0, state(h=45_000.0, v=4000.0, gamma_deg=-20.0, m=DRY - 1.0))
    lo = np.array(CONFIG.domain.to_domain().lower)
    hi = np.array(CONFIG.domain.to_domain().upper)
    assert all(np.all((lo <= row) & (row <= hi)) for rows in seen for row in rows)
    assert z[0] == 40_000.0 and z[2] == 10.0 and z[5] == 0.0
    assert dyn.flight_condition(0.0, state(h=45_000.0))[0] == pytest.approx(45_000.0)


def test_no_trim_propagates():
    dyn = TrimmedDynamics(CONFIG, toy_aero(cm0=0.5))
    with pytest.raises(TrimError, match="no trim in delta"):
        dyn.rhs(0.0, state())


def test_initial_state_from_config():
    cfg = StudyConfig(
        initial=InitialState(altitude_m=24_000, mach=6, gamma_deg=2, propellant_kg=90)
    )
    x0 = initial_state(cfg)
    a = atmosphere(24_000.0)[3]
    np.testing.assert_allclose(
        x0,
        [R_EARTH_M + 24_000, 6 * a, math.radians(2), cfg.vehicle.dry_mass_kg + 90, 0.0],
        rtol=1e-15,
    )
    assert initial_state(CONFIG)[3] == DRY + CONFIG.vehicle.propellant_mass_kg


def test_injected_atmosphere_is_used():
    def isothermal(h):
        return 250.0, 1000.0, 0.02, 300.0

    dyn = TrimmedDynamics(CONFIG, toy_aero(cd=0.02), atmosphere=isothermal)
    xdot, z = dyn.rhs(0.0, state(v=1500.0, gamma_deg=0.0))
    assert z[1] == 5.0
    assert xdot[1] == pytest.approx(-0.5 * 0.02 * 1500.0**2 * AREA * 0.02 / (DRY + 100.0))
    assert initial_state(CONFIG, isothermal)[1] == 300.0 * CONFIG.initial.mach


def test_rows_path_is_the_scalar_right_hand_side():
    """aero_inputs_rows + rates_rows at the trimmed delta give rhs's z and x' on every
    row (clamped rows included), with nonzero forces so that every rate term counts."""
    prov = toy_aero(cd=0.02, cl=0.05, mdot=3.0)
    dyn = TrimmedDynamics(CONFIG, prov)
    t = np.array([0.0, 40.0, 75.0, 10.0])
    x = np.stack(
        [
            state(h=22_000.0, v=1500.0, gamma_deg=1.0),
            state(h=25_000.0, v=1800.0, gamma_deg=1.5, m=DRY + 80.0),
            state(h=31_000.0, v=2100.0, gamma_deg=-2.0, m=DRY + 40.0),
            state(h=45_000.0, v=4000.0, gamma_deg=-20.0, m=DRY - 1.0),  # clamped
        ]
    )
    scalar = [dyn.rhs(tk, xk) for tk, xk in zip(t, x, strict=True)]
    z, rho = dyn.aero_inputs_rows(t, x, np.array([z[IDX_DELTA] for _, z in scalar]))
    assert np.allclose(z, [z for _, z in scalar], rtol=1e-14, atol=1e-12)
    rates = dyn.rates_rows(x, z, prov.evaluate(z), rho)
    assert np.allclose(rates, [f for f, _ in scalar], rtol=1e-12, atol=1e-15)
