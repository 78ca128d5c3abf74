"""Whole trajectories on an analytic toy aero model: terminations, z, counts."""

from __future__ import annotations

import numpy as np
import pytest
from toy_scenario import TOY_CONFIG

from altraj.common.domain import IDX_DELTA
from altraj.orchestrator.config import (
    ControlLaw,
    DomainConfig,
    StudyConfig,
)
from altraj.orchestrator.core.aero import CountingProvider, FunctionProvider
from altraj.orchestrator.core.dynamics import R_EARTH_M, TrimmedDynamics
from altraj.orchestrator.core.metrics import flight_values
from altraj.orchestrator.core.trajectory import integrate_trajectory

CONFIG = TOY_CONFIG
FAR = CONFIG.control.far[0]  # the default fuel schedule is constant


def ascent(cd0=0.01, mdot=30.0, cm_mach=0.0):
    """A scramjet-like toy: lift linear in alpha and delta, net CD falling with far
    (thrust), Cm = 0.002 (alpha - 2) + cm_mach (M - 5) - 0.001 delta, constant mdot_air."""

    def f(z):
        mach, alpha, delta, far = z[:, 1], z[:, 2], z[:, 3], z[:, 4]
        cl = 0.01 * alpha + 0.001 * delta
        cd = cd0 - 1.3 * far + 0.5 * cl**2
        cm = 0.002 * (alpha - 2.0) + cm_mach * (mach - 5.0) - 0.001 * delta
        return np.column_stack([cd, cl, cm, np.full(len(z), mdot)])

    return FunctionProvider(f)


def test_reaches_the_final_time_and_stays_consistent():
    outer = CountingProvider(ascent())
    traj = integrate_trajectory(CONFIG, outer)
    assert traj.status == "final_time" and traj.message == "reached the final time t = 120 s"
    assert traj.t[0] == 0.0 and traj.t[-1] == CONFIG.integrator.t_final_s
    assert np.all(np.diff(traj.t) > 0)
    assert np.max(np.diff(traj.t)) <= CONFIG.integrator.max_step_s
    n = len(traj.t)
    assert traj.states.shape == (n, 5) and traj.z.shape == (n, 6)
    # an accelerating climb, trimmed all along
    assert traj.mach[-1] > 8.0 and traj.altitude_m[-1] > 25_000.0
    np.testing.assert_allclose(traj.delta_deg, 2.0 * (traj.alpha_deg - 2.0), atol=1e-6)
    # counts: every rhs is >= 2 aero rows (Cm rows + one full row); all rows counted
    assert traj.aero_calls == outer.calls
    assert 2 * traj.rhs_evaluations <= traj.aero_calls <= 4 * traj.rhs_evaluations
    assert traj.rhs_evaluations >= 6 * (n - 1)


def test_z_at_each_step_is_the_aero_input_of_that_state():
    """The stored z(t_k) are the FSAL stage's: a fresh right-hand side at (t_k, x_k)
    gives the same flight condition and, to the trim tolerance, the same delta."""
    traj = integrate_trajectory(CONFIG, ascent())
    fresh = TrimmedDynamics(CONFIG, ascent())
    for t, x, z in zip(traj.t, traj.states, traj.z, strict=True):
        _, z_fresh = fresh.rhs(t, x)
        np.testing.assert_array_equal(np.delete(z, IDX_DELTA), np.delete(z_fresh, IDX_DELTA))
        assert z[IDX_DELTA] == pytest.approx(z_fresh[IDX_DELTA], abs=1e-6)
    np.testing.assert_allclose(traj.z[:, 0], traj.altitude_m, rtol=0, atol=1e-8)
    np.testing.assert_allclose(traj.propellant_kg, traj.mass_kg - CONFIG.vehicle.dry_mass_kg)


def test_propellant_exhausted_at_the_closed_form_time():
    """Constant far and mdot_air: the tank empties at t = m_prop / (far mdot_air)."""
    t_empty = 60.0
    mdot = CONFIG.initial_propellant_kg / (FAR * t_empty)
    traj = integrate_trajectory(CONFIG, ascent(mdot=mdot))
    assert traj.status == "propellant_exhausted"
    assert traj.t[-1] == pytest.approx(t_empty, rel=1e-9)
    assert traj.propellant_kg[-1] == pytest.approx(0.0, abs=1e-6)
    assert traj.propellant_kg[-1] >= 0.0
    assert "propellant exhausted at t = 60 s" in traj.message


def test_leaving_the_altitude_bound_ends_on_the_boundary():
    config = StudyConfig(domain=DomainConfig(altitude_m=(15_000.0, 23_000.0)))
    traj = integrate_trajectory(config, ascent())
    assert traj.status == "left_domain:h"
    assert traj.altitude_m[-1] == pytest.approx(23_000.0, abs=1e-6)
    assert traj.altitude_m[-1] <= 23_000.0  # the admissible side of the crossing
    assert np.all(traj.altitude_m <= 23_000.0)
    assert traj.message.startswith("h = 23000 m reached the domain bounds [15000, 23000] m")
    assert np.isfinite(traj.z).all()


def test_leaving_the_mach_bound():
    traj = integrate_trajectory(CONFIG, ascent(cd0=0.06))  # drag wins: it slows down
    assert traj.status == "left_domain:mach"
    assert traj.mach[-1] == pytest.approx(4.0, abs=1e-9) and traj.mach[-1] >= 4.0


def test_leaving_the_alpha_bound():
    law = ControlLaw(pitch_times_s=[0.0, 30.0], pitch_deg=[4.5, 16.0])
    traj = integrate_trajectory(StudyConfig(control=law), ascent())
    assert traj.status == "left_domain:alpha"
    assert traj.alpha_deg[-1] == pytest.approx(10.0, abs=1e-9) and traj.alpha_deg[-1] <= 10.0


def test_no_trim_ends_the_trajectory_and_keeps_the_message():
    """Cm grows with Mach faster than the elevator can follow: delta would pass 20 deg."""
    traj = integrate_trajectory(CONFIG, ascent(cm_mach=0.02))
    assert traj.status == "no_trim"
    assert traj.message.startswith("cannot trim beyond t = ")
    assert "no trim in delta [-20, 20] deg at t=" in traj.message
    assert 0.0 < traj.t[-1] < CONFIG.integrator.t_final_s
    assert np.all(traj.delta_deg <= 20.0)
    assert len(traj.t) == len(traj.states) == len(traj.z)


def test_no_trim_at_the_start_gives_the_initial_point():
    traj = integrate_trajectory(CONFIG, ascent(cm_mach=1.0, cd0=0.0))
    assert traj.status == "no_trim" and traj.t.tolist() == [0.0]
    assert np.isnan(traj.delta_deg[0])
    assert traj.altitude_m[0] == pytest.approx(CONFIG.initial.altitude_m)


def test_starting_outside_the_domain_is_reported_without_any_call():
    # a config refuses such a start (test_config); the integrator's guard still holds
    config = StudyConfig().model_copy(update={"domain": DomainConfig(mach=(5.5, 10.0))})
    outer = CountingProvider(ascent())
    traj = integrate_trajectory(config, outer)
    assert traj.status == "left_domain:mach" and traj.t.tolist() == [0.0]
    assert outer.calls == 0 and traj.rhs_evaluations == 0


def test_states_at_any_time_from_the_dense_output_hold_the_last_state():
    """The kept interpolants reproduce the steps, agree with a much tighter run
    between them (to the production tolerance, not to a straight line's error), and
    hold the last state beyond the end."""
    config = StudyConfig(domain=DomainConfig(altitude_m=(15_000.0, 23_000.0)))
    traj = integrate_trajectory(config, ascent())
    np.testing.assert_allclose(traj.states_at(traj.t), traj.states, rtol=1e-13)
    tight = config.model_copy(
        update={"integrator": config.integrator.model_copy(update={"rtol": 1e-10})}
    )
    fine = integrate_trajectory(tight, ascent())
    mid = 0.5 * (traj.t[1:] + traj.t[:-1])
    dense_error = np.abs(traj.states_at(mid) - fine.states_at(mid))[:, 0]
    linear_error = np.abs(0.5 * (traj.states[1:] + traj.states[:-1]) - fine.states_at(mid))[:, 0]
    assert dense_error.max() < 0.01 * linear_error.max()
    beyond = traj.states_at(np.array([traj.t[-1] + 1.0, 1e4]))
    np.testing.assert_array_equal(beyond, np.vstack([traj.states[-1]] * 2))


def test_flight_values_are_altitude_and_unclamped_mach():
    traj = integrate_trajectory(CONFIG, ascent())
    values = flight_values(traj.states)
    np.testing.assert_allclose(values[:, 0], traj.altitude_m)
    np.testing.assert_allclose(values[:, 1], traj.mach, rtol=1e-12)


def untrimmable_above(provider, h_max_m):
    """``provider`` with Cm pushed far nose-up above ``h_max_m``: no elevator trims there."""

    def f(z):
        y = provider.evaluate(z)
        y[:, 2] += np.where(z[:, 0] > h_max_m, 1.0, 0.0)
        return y

    return FunctionProvider(f)


def test_trim_failure_is_located_at_the_true_boundary_not_the_last_step():
    """Issue 11: with Cm untrimmable above an altitude the trajectory ends where it
    reaches that altitude (an independent computation: the same climb with the
    altitude as a domain guard, located by root finding), not at the last accepted
    step before the first failing stage."""
    h_max = 23_000.0
    traj = integrate_trajectory(CONFIG, untrimmable_above(ascent(), h_max))
    guarded = StudyConfig(
        **{
            **CONFIG.model_dump(),
            "domain": {**CONFIG.domain.model_dump(), "altitude_m": (15e3, h_max)},
        }
    )
    truth = integrate_trajectory(guarded, ascent())
    assert truth.status == "left_domain:h"
    assert traj.status == "no_trim"
    assert traj.t[-1] == pytest.approx(truth.t[-1], abs=5e-3)
    assert traj.t[-1] <= truth.t[-1] + 1e-9
    assert np.isfinite(traj.z).all()  # every kept step is trimmed
    assert "no trim in delta" in traj.message and "h=23000 m" in traj.message  # where, why


def test_convenience_arrays():
    traj = integrate_trajectory(CONFIG, ascent())
    np.testing.assert_allclose(traj.altitude_m, traj.states[:, 0] - R_EARTH_M)
    np.testing.assert_allclose(traj.gamma_deg, np.degrees(traj.states[:, 2]))
    assert traj.gamma_deg[0] == pytest.approx(CONFIG.initial.gamma_deg)
    assert traj.mach[0] == pytest.approx(CONFIG.initial.mach)
    np.testing.assert_array_equal(traj.far, FAR)
    assert traj.mass_kg[0] == CONFIG.vehicle.dry_mass_kg + CONFIG.initial_propellant_kg
    assert np.all(np.diff(traj.downrange_m) > 0) and np.all(traj.velocity_mps > 0)


def test_a_stage_thrown_out_of_the_atmosphere_ends_the_trajectory_not_the_decision():
    """A wild surrogate (CL x 1000 above the start altitude + 500 m) throws a Runge-Kutta
    stage below 0 m: the trajectory ends at its last accepted step, leaving the domain
    in altitude, instead of the atmosphere's error ending the decision."""
    base = ascent()

    def wild(z):
        y = base.evaluate(z).copy()
        y[z[:, 0] > CONFIG.initial.altitude_m + 500.0, 1] *= 1e3
        return y

    traj = integrate_trajectory(CONFIG, FunctionProvider(wild))
    assert traj.status == "left_domain:h" and "left the atmosphere" in traj.message
    assert 0.0 < traj.t[-1] < CONFIG.integrator.t_final_s
    h = traj.altitude_m
    assert np.all((h > CONFIG.domain.altitude_m[0]) & (h < CONFIG.domain.altitude_m[1]))
