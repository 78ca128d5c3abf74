"""US76 atmosphere against the `ambiance` package, scalar path against vector path."""

from __future__ import annotations

import numpy as np
import pytest
from ambiance import Atmosphere

from altraj.common.atmosphere import GAMMA, R_AIR, atmosphere, atmosphere_array

ALTITUDES = np.linspace(0.0, 50_000.0, 501)


def test_matches_ambiance_0_to_50_km() -> None:
    T, p, rho, a = atmosphere_array(ALTITUDES)
    ref = Atmosphere(ALTITUDES)
    np.testing.assert_allclose(T, ref.temperature, rtol=1e-9)
    # published US76 base pressures are rounded to 7 digits; ambiance integrates them
    np.testing.assert_allclose(p, ref.pressure, rtol=1e-5)
    np.testing.assert_allclose(rho, ref.density, rtol=1e-5)
    np.testing.assert_allclose(a, ref.speed_of_sound, rtol=1e-9)


def test_scalar_equals_vector() -> None:
    vec = np.column_stack(atmosphere_array(ALTITUDES))
    sca = np.array([tuple(atmosphere(float(z))) for z in ALTITUDES])
    np.testing.assert_allclose(sca, vec, rtol=1e-13)


def test_layer_bases_and_gas_law() -> None:
    s = atmosphere(20_000.0 * 6_356_766.0 / (6_356_766.0 - 20_000.0))  # H = 20 km
    assert s.temperature_k == pytest.approx(216.65)
    assert s.pressure_pa == pytest.approx(5474.889, rel=2e-6)  # bases are rounded
    assert s.density_kg_m3 == pytest.approx(s.pressure_pa / (R_AIR * s.temperature_k))
    assert s.speed_of_sound_m_s == pytest.approx(np.sqrt(GAMMA * R_AIR * s.temperature_k))


@pytest.mark.parametrize("z", [-1.0, 1e6, float("nan")])
def test_out_of_range_raises(z: float) -> None:
    with pytest.raises(ValueError, match="altitude"):
        atmosphere(z)
    with pytest.raises(ValueError, match="altitude"):
        atmosphere_array([0.0, z])
