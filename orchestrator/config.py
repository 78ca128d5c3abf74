"""The study configuration: scenario (vehicle, initial state, control law, integrator,
domain), prior corridor, DoE, surrogates, infill and stopping.

Loaded from TOML and validated by pydantic; every value defaults to the example
ascent of MODEL.md, so an empty file (or no file) is the default study. A wrong
value raises :class:`ConfigError` whose message is one line naming the field.
"""

from __future__ import annotations

import tomllib
from itertools import pairwise
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from altraj.common.atmosphere import MAX_ALTITUDE_M
from altraj.common.domain import Domain
from altraj.common.errors import UserError
from altraj.common.vehicle import VEHICLE, Vehicle

if TYPE_CHECKING:
    from altraj.orchestrator.core.strategies import InfillStrategy


class ConfigError(UserError, ValueError):
    """A configuration value is wrong; the message names the field in one line."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _check_table(times: list[float], values: list[float], name: str) -> None:
    if len(times) != len(values):
        raise ValueError(f"{name}: {len(times)} times but {len(values)} values")
    if len(times) < 1:
        raise ValueError(f"{name}: needs at least one point")
    if any(b <= a for a, b in pairwise(times)):
        raise ValueError(f"{name}: times must be strictly increasing")


class VehicleConfig(_Section):
    """The vehicle's masses, tank, reference quantities and c.g. law: the fields of
    :data:`altraj.common.vehicle.CONFIGURABLE`, defaults from the built-in demonstrator.
    The dynamics use them, and so does the exact model (:meth:`to_vehicle`)."""

    dry_mass_kg: float = Field(VEHICLE.dry_mass_kg, gt=0)
    propellant_mass_kg: float = Field(VEHICLE.propellant_mass_kg, gt=0, description="full tank")
    reference_area_m2: float = Field(VEHICLE.reference_area_m2, gt=0)
    mean_chord_m: float = Field(VEHICLE.mean_chord_m, gt=0, description="Cm reference length")
    dry_cg_x_fraction: float = Field(VEHICLE.dry_cg_x_fraction, description="dry c.g. / length")
    tank_x_fraction: float = Field(VEHICLE.tank_x_fraction, description="tank centroid / length")

    def to_vehicle(self) -> Vehicle:
        """The full vehicle definition with these values."""
        return VEHICLE.with_overrides(self.model_dump())


class InitialState(_Section):
    """State at t = 0: altitude [m], Mach [-], flight-path angle [deg], propellant [kg]."""

    altitude_m: float = Field(22_000.0, gt=0)
    mach: float = Field(5.0, gt=0)
    gamma_deg: float = Field(1.5, ge=-90, le=90)
    propellant_kg: float | None = Field(None, ge=0, description="default: a full tank")
    downrange_m: float = 0.0


class ControlLaw(_Section):
    """Open-loop guidance: piecewise-linear pitch attitude theta_cmd(t) [deg] and
    fuel-to-air ratio far(t) [-], held constant beyond the tables' ends."""

    # The example ascent (MODEL.md): a pull-up, a push-over and a second climb, with
    # the fuel-to-air ratio raised, cut back and raised again, below the thermal-choking
    # limit all along (docs/model.md); Mach 5 at 22 km to Mach 8.1 at 31.7 km in 120 s,
    # q 42-72 kPa, alpha 1.3-4.1 deg, delta -0.1-2.4 deg.
    pitch_times_s: list[float] = [0.0, 10.0, 30.0, 60.0, 90.0, 120.0]
    pitch_deg: list[float] = [5.5, 6.5, 5.0, 5.5, 4.5, 4.5]
    far_times_s: list[float] = [0.0, 20.0, 50.0, 80.0, 120.0]
    far: list[float] = [0.013, 0.016, 0.021, 0.012, 0.02]

    @model_validator(mode="after")
    def _tables(self) -> ControlLaw:
        _check_table(self.pitch_times_s, self.pitch_deg, "pitch table")
        _check_table(self.far_times_s, self.far, "far table")
        return self


class IntegratorConfig(_Section):
    """Dormand-Prince RK45 settings; states are (r [m], v [m/s], gamma [rad], m [kg],
    downrange [m]) and the error norm is scipy's (rtol * |x| + atol)."""

    # rtol 1e-4 is looser than needed for convergence: halving rtol and atol moves
    # the final altitude and Mach of the example ascent by ~2e-4 % (docs/benchmarks.md;
    # a test checks < 0.01 %). The integrator restarts at every corner of the control
    # tables, so the steps are set by those segments and max_step, not by rtol.
    rtol: float = Field(1e-4, gt=0, lt=1)
    atol: list[float] = Field(
        default=[1.0, 1e-2, 1e-6, 1e-3, 10.0],
        description="absolute tolerances per state: r, v, gamma, m, downrange",
        min_length=5,
        max_length=5,
    )
    t_final_s: float = Field(120.0, gt=0)
    max_step_s: float = Field(10.0, gt=0)
    trim_tol_deg: float = Field(1e-7, gt=0, description="tolerance on the trimmed elevator")
    reference_tolerance_factor: float = Field(
        0.01,
        gt=0,
        le=1,
        description="the reference for errors is integrated at rtol and atol times this",
    )


class DomainConfig(_Section):
    """Bounds of the exact model's domain; leaving it ends a trajectory."""

    altitude_m: tuple[float, float] = (15_000.0, 40_000.0)
    mach: tuple[float, float] = (4.0, 10.0)
    alpha_deg: tuple[float, float] = (-4.0, 10.0)
    delta_deg: tuple[float, float] = (-20.0, 20.0)
    far: tuple[float, float] = (0.0, 0.04)
    propellant_kg: tuple[float, float] = Field(
        (0.0, VEHICLE.propellant_mass_kg), description="default: empty to the vehicle's full tank"
    )

    def to_domain(self) -> Domain:
        pairs = (
            self.altitude_m,
            self.mach,
            self.alpha_deg,
            self.delta_deg,
            self.far,
            self.propellant_kg,
        )
        return Domain(tuple(p[0] for p in pairs), tuple(p[1] for p in pairs))

    @model_validator(mode="after")
    def _ordered(self) -> DomainConfig:
        for name in type(self).model_fields:
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: lower bound {lo} must be below upper bound {hi}")
        lo, hi = self.altitude_m
        if not (lo >= 0.0 and hi <= MAX_ALTITUDE_M):
            raise ValueError(
                f"altitude_m: [{lo:g}, {hi:g}] leaves the standard atmosphere's "
                f"[0, {MAX_ALTITUDE_M:.0f}] m"
            )
        return self


class PriorCorridor(_Section):
    """A prior-knowledge trajectory and the corridor half-widths the adapted LHS
    scatters (h, M, m_prop) in (paper Sec. 3.1.2). It need not contain the true one."""

    times_s: list[float] = [0.0, 120.0]
    altitude_m: list[float] = [22_000.0, 30_000.0]
    mach: list[float] = [5.0, 8.0]
    propellant_kg: list[float] = Field(
        [VEHICLE.propellant_mass_kg, 0.6 * VEHICLE.propellant_mass_kg],
        description="default: a full tank to 60 % of it",
    )
    half_width_altitude_m: float = Field(3000.0, gt=0)
    half_width_mach: float = Field(0.5, gt=0)
    half_width_propellant_kg: float = Field(
        0.25 * VEHICLE.propellant_mass_kg, gt=0, description="default: a quarter of the tank"
    )

    @model_validator(mode="after")
    def _tables(self) -> PriorCorridor:
        _check_table(self.times_s, self.altitude_m, "prior altitude")
        _check_table(self.times_s, self.mach, "prior mach")
        _check_table(self.times_s, self.propellant_kg, "prior propellant")
        return self


class SurrogateConfig(_Section):
    """One GP per output (paper Sec. 3.3)."""

    kernel: Literal["matern52", "matern32", "rbf"] = "matern52"
    restarts: int = Field(3, ge=0, description="random restarts of the LML optimiser")
    noise_bounds: tuple[float, float] = (1e-10, 1e-2)
    length_scale_bounds: tuple[float, float] = (1e-2, 1e2)
    warm_start: bool = True
    update_policy: str = Field(
        "refit",
        description="how the bank follows the DoE (orchestrator/core/updating.py): refit "
        "(the paper: re-optimise at every decision), every_k or gradient (grow the Cholesky "
        "factors in O(n^2 k) and re-optimise on every k-th update, or when the likelihood "
        "gradient says the hyperparameters moved)",
    )
    reoptimise_every: int = Field(
        5, ge=1, description="every_k: re-optimise on every k-th update; gradient: at the latest"
    )
    gradient_tolerance: float = Field(
        0.02,
        gt=0,
        description="gradient: re-optimise when max |dLML/dtheta| / n exceeds this [nats/point]",
    )
    fit_threads: int = Field(
        0,
        ge=0,
        description="threads fitting the four GPs' hyperparameters concurrently (one BLAS "
        "thread each; the fit is the same whatever the count); 0: one per usable CPU, at most 4; "
        "fewer than 100 training points are fitted serially (faster there)",
    )
    hyperparameter_draws: int = Field(
        32,
        ge=0,
        description="importance-weighted hyperparameter draws for the band and the error "
        "estimate (orchestrator/core/calibration.py); 0: plug-in",
    )
    predictive_calibration: str = Field(
        "none",
        description="a registered rescaling of the error estimate's output covariance by "
        "leave-one-out or one-step-ahead residuals (orchestrator/core/loo_calibration.py): "
        "none, loo-global, loo-local, loo-kriging, prequential",
    )

    @field_validator("update_policy")
    @classmethod
    def _known_policy(cls, name: str) -> str:
        from altraj.orchestrator.core.updating import UPDATE_POLICIES

        UPDATE_POLICIES.get(name)
        return name

    @field_validator("predictive_calibration")
    @classmethod
    def _known_calibration(cls, name: str) -> str:
        from altraj.orchestrator.core.loo_calibration import PREDICTIVE_CALIBRATIONS

        PREDICTIVE_CALIBRATIONS.get(name)
        return name


class InfillConfig(_Section):
    """``mode = "sync"`` is the paper: evaluate an iteration's 1-4 points, then refit.
    ``"async"`` fills the pool: whenever a result returns, refit, re-integrate and give
    every idle worker a batch point chosen on the variance conditioned on the points
    still running (DESIGN.md, "Pool-filling")."""

    strategy: str = Field("gp", description="a registered infill strategy (core/strategies.py)")
    mode: Literal["sync", "async"] = "sync"
    initial_points: int = Field(20, ge=2)
    seed: int = Field(0, ge=0)
    candidate_step_s: float = Field(
        0.5, gt=0, description="spacing [s] of the infill candidates along the trajectory"
    )
    points_per_iteration: int = Field(
        0,
        ge=0,
        description="sync: 0 picks the paper's 1-4 points (each output's variance peak) per "
        "iteration; k > 0 picks k, greedily on the variance conditioned on the points already "
        "chosen (set it to the worker count to keep every worker busy)",
    )

    @field_validator("strategy")
    @classmethod
    def _known_strategy(cls, name: str) -> str:
        strategy_class(name)
        return name

    @property
    def offline(self) -> bool:
        """Whether the strategy is offline (``none``: one DoE of the budget's size)."""
        return strategy_class(self.strategy).offline


def strategy_class(name: str) -> type[InfillStrategy]:
    """The registered infill strategy class ``name`` (ValueError naming the known ones);
    the registry is imported here, not at the top: the core imports this module."""
    from altraj.orchestrator.core.strategies import STRATEGIES

    return STRATEGIES.get(name)


class AccuracyConfig(_Section):
    """How errors against the reference are measured (docs/benchmarks.md, "Accuracy"):
    on a grid of this step [s] over the reference's time span, from the dense output of
    both trajectories."""

    grid_step_s: float = Field(0.5, gt=0, description="time step of the error grid [s]")


FailureAction = Literal["drop", "abort"]


class FailureConfig(_Section):
    """What a failed evaluation does, per failure class (docs/adapters.md).

    A ``transient`` failure is first retried (on any worker) until ``max_attempts``
    attempts were made. A failure that is final is stored with its message and log
    tail and then either dropped (``drop``: the point counts as known, so the next
    infill picks the next best one) or ends the study (``abort``).
    """

    max_attempts: int = Field(3, ge=1, description="attempts per job (transient retries)")
    transient: FailureAction = "drop"
    permanent: FailureAction = "drop"
    invalid_output: FailureAction = "drop"
    # failure-aware infill (orchestrator/core/failures.py, docs/adapters.md)
    avoid_radius: float = Field(
        0.02, ge=0, description="no infill within this unit-cube distance of a failed point"
    )
    failure_model: Literal["kde", "none"] = "kde"
    kde_bandwidth: float = Field(0.02, gt=0, description="unit-cube kernel width of the model")
    kde_threshold: float = Field(0.5, gt=0, lt=1, description="avoid where P(fail) exceeds it")


class PlausibilityConfig(_Section):
    """The gate every result passes before it enters the DoE
    (orchestrator/core/plausibility.py, docs/adapters.md "Plausibility gate").

    Bounds [lo, hi] per output; unset ones take the physics defaults of
    :func:`altraj.orchestrator.core.plausibility.default_bounds`. A result is an
    outlier when an output lies more than ``outlier_sigma`` predictive standard
    deviations from the current surrogate (checked once the surrogate has at least
    ``outlier_min_points`` points); ``outlier_policy`` ``reevaluate`` runs it once
    more (kept if the code reproduces it), ``quarantine`` drops it, ``accept`` keeps it.
    """

    cd: tuple[float, float] | None = Field(None, description="[lo, hi] of CD (unset: -5, 5)")
    cl: tuple[float, float] | None = Field(None, description="[lo, hi] of CL (unset: -5, 5)")
    cm: tuple[float, float] | None = Field(None, description="[lo, hi] of Cm (unset: -5, 5)")
    mdot_air_kg_s: tuple[float, float] | None = Field(
        None, description="[lo, hi] of mdot_air [kg/s] (unset: 0, rho V S at h_min, M_max)"
    )
    # 50 and 15: legitimate results of the representative model reached 28.5 predictive
    # standard deviations on a 10-point DoE, at most 7.9 on 20 points (docs/adapters.md)
    outlier_sigma: float = Field(
        50.0, gt=0, description="predictive standard deviations that make a result suspect"
    )
    outlier_min_points: int = Field(
        15, ge=2, description="DoE points the surrogate needs before the outlier test"
    )
    outlier_policy: Literal["reevaluate", "quarantine", "accept"] = "reevaluate"

    @model_validator(mode="after")
    def _ordered(self) -> PlausibilityConfig:
        for name in ("cd", "cl", "cm", "mdot_air_kg_s"):
            pair = getattr(self, name)
            if pair is not None and not pair[0] < pair[1]:
                raise ValueError(f"{name}: lower bound {pair[0]} must be below {pair[1]}")
        return self


class StopConfig(_Section):
    """Stagnation (paper Sec. 3.4): mean normalised difference between the trajectory at
    iteration n and n-q, q = 1..window, below ``tolerance`` for ``patience`` iterations.

    ``band`` (docs/band.md): stop when the ``band_quantiles`` band of ``band_samples``
    posterior-sample trajectories is narrower than ``band_tolerance`` relative to h and
    Mach over the whole flight; ``band+stagnation``: when both hold. A band is computed
    and stored every iteration when the rule needs one or ``band_samples`` > 0.
    """

    rule: str = Field(
        "stagnation", description="registered stop rule(s), '+' for all of them (stop_rules.py)"
    )
    tolerance: float = Field(1e-4, gt=0)
    window: int = Field(5, ge=1)
    patience: int = Field(5, ge=1)
    budget: int = Field(250, ge=2, description="maximum exact calls, initial DoE included")
    band_tolerance: float = Field(
        1e-3, gt=0, description="max over time of (hi - lo) / |median| of h and Mach"
    )
    band_samples: int = Field(
        0, ge=0, description="sample trajectories per iteration (0: 32 if the rule needs them)"
    )
    band_quantiles: tuple[float, float] = (0.05, 0.95)
    error_tolerance: float = Field(
        0.01, gt=0, description="rule 'error': estimated mean error of h and Mach [%]"
    )
    error_confidence: float = Field(
        0.9, gt=0, lt=1, description="rule 'error': probability that the error is below"
    )
    error_estimate: bool = Field(
        False, description="compute the linearised error estimate even if no rule needs it"
    )

    @field_validator("rule")
    @classmethod
    def _known_rule(cls, rule: str) -> str:
        from altraj.orchestrator.core.stop_rules import rule_names

        rule_names(rule)
        return rule

    @model_validator(mode="after")
    def _band(self) -> StopConfig:
        lo, hi = self.band_quantiles
        if not 0.0 < lo < hi < 1.0:
            raise ValueError(f"band_quantiles: need 0 < lower < upper < 1, got ({lo}, {hi})")
        if self.band_samples == 1:
            raise ValueError("band_samples: a band needs at least 2 sample trajectories")
        return self


def _tank_defaults(data: Any) -> Any:
    """Fill the defaults that follow the vehicle's tank (the domain's m_prop range, the
    prior's propellant table and half-width) when the data leaves them out."""
    if not isinstance(data, dict):
        return data
    vehicle = data.get("vehicle", {})
    if isinstance(vehicle, VehicleConfig):
        vehicle = vehicle.model_dump()
    tank = vehicle.get("propellant_mass_kg") if isinstance(vehicle, dict) else None
    if not isinstance(tank, int | float) or isinstance(tank, bool) or not tank > 0:
        return data  # the default tank, or a bad value the validation will name
    data = dict(data)
    for section, defaults in (
        ("domain", {"propellant_kg": (0.0, tank)}),
        ("prior", {"propellant_kg": [tank, 0.6 * tank], "half_width_propellant_kg": 0.25 * tank}),
    ):
        given = data.get(section, {})
        if isinstance(given, dict):
            data[section] = {**defaults, **given}
    return data


class ScenarioInfo(_Section):
    """What a scenario is (shown by ``altraj scenarios``); no effect on the study."""

    name: str = "example-ascent"
    description: str = "Mach 5 at 22 km to Mach 8.1 at 31.7 km in 120 s (the quick start)"


class StudyConfig(_Section):
    """The whole study; every section defaults to the example ascent."""

    scenario: ScenarioInfo = ScenarioInfo()
    vehicle: VehicleConfig = VehicleConfig()
    initial: InitialState = InitialState()
    control: ControlLaw = ControlLaw()
    integrator: IntegratorConfig = IntegratorConfig()
    domain: DomainConfig = DomainConfig()
    prior: PriorCorridor = PriorCorridor()
    surrogate: SurrogateConfig = SurrogateConfig()
    infill: InfillConfig = InfillConfig()
    failures: FailureConfig = FailureConfig()
    plausibility: PlausibilityConfig = PlausibilityConfig()
    stop: StopConfig = StopConfig()
    accuracy: AccuracyConfig = AccuracyConfig()

    _tank = model_validator(mode="before")(_tank_defaults)

    @model_validator(mode="after")
    def _inside_domain(self) -> StudyConfig:
        if not self.infill.offline and self.infill.initial_points > self.stop.budget:
            raise ValueError(
                f"stop.budget: {self.stop.budget} exact calls cannot cover the "
                f"{self.infill.initial_points} points of the initial DoE (infill.initial_points)"
            )
        d = self.domain
        for name, value, (lo, hi) in (
            ("altitude_m", self.initial.altitude_m, d.altitude_m),
            ("mach", self.initial.mach, d.mach),
        ):
            if not lo <= value <= hi:
                raise ValueError(
                    f"initial.{name}: {value:g} is outside the domain's [{lo:g}, {hi:g}]"
                )
        lo, hi = d.far
        if not all(lo <= f <= hi for f in self.control.far):
            raise ValueError(f"control.far: values must lie in the domain's far range [{lo}, {hi}]")
        lo, hi = d.propellant_kg
        if not lo <= self.initial_propellant_kg <= hi:
            raise ValueError(
                f"initial.propellant_kg: {self.initial_propellant_kg} kg is outside the domain's "
                f"propellant range [{lo}, {hi}] kg"
            )
        if self.initial_propellant_kg > self.vehicle.propellant_mass_kg:
            raise ValueError("initial.propellant_kg: more than the vehicle's tank holds")
        return self

    @property
    def initial_propellant_kg(self) -> float:
        p = self.initial.propellant_kg
        return self.vehicle.propellant_mass_kg if p is None else p


def _first_error_line(exc: ValidationError, source: str) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "(top level)"
    msg = err["msg"].removeprefix("Value error, ")
    more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
    line = f"{source}: {where}: {msg}{more}"
    return line.replace("\r", "\\r").replace("\n", "\\n")  # one line, whatever the key


def parse_config(data: dict, source: str = "config") -> StudyConfig:
    """Validate a mapping (as read from TOML) into a :class:`StudyConfig`."""
    try:
        return StudyConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_first_error_line(exc, source)) from None


def load_config(path: str | Path | None) -> StudyConfig:
    """Read and validate a TOML file; ``None`` gives the defaults (the example ascent)."""
    if path is None:
        return StudyConfig()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    return parse_config(data, str(path))
