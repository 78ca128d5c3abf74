"""The representative aero-propulsive model: a 2-D nose-to-tail scramjet vehicle.

z = (h [m], M [-], alpha [deg], delta [deg], far [-], m_prop [kg]) ->
y = (CD, CL, Cm, mdot_air [kg/s]) in :mod:`altraj.common.domain` order (MODEL.md).

In the spirit of Bolender & Doman (J. Spacecraft Rockets 44(2), 2007) [BD07]:

* airframe panels (upper surface, forebody ramp, cowl underside) by shock-expansion
  theory on the free stream, plus Eckert reference-temperature turbulent skin friction;
* inlet: forebody shock, shock-on-lip capture (C^inf-smoothed switch between full
  capture and spillage), internal ramp shocks and the cowl shock turning the flow back
  to the engine axis (combustor entry at T3 ~ 800-2000 K, M3 ~ 1.7-2.4 in flight);
* combustor: hydrogen heat release with an ignition efficiency falling off below
  ~800 K of combustor-entry temperature, Rayleigh flow in a divergent duct discretised
  as constant-area segments between isentropic area steps; thermal choking is a
  limit: heat beyond it is not released (a kink at the choking far, docs/model.md);
* internal nozzle: isentropic expansion by a fixed area ratio; the engine's force is
  the change of its momentum flux (axial and normal: thrust enters CD, CL and Cm);
* aftbody (external nozzle): exhaust pressure decaying to ambient along the aftbody,
  p(s)/p_e = 1 / (1 + (s/L_a)(p_e/p_inf - 1)) [Chavez & Schmidt, J. Guid. Control Dyn.
  17(6), 1994, as used in BD07], integrated in closed form;
* elevator: all-moving flat plate in the free stream, shock-expansion on both sides.

Forces are summed in the body frame (x aft along the engine axis, z up, origin at the
nose; see :mod:`altraj.common.vehicle`), then projected on wind axes. CD is the net
drag-minus-thrust along the velocity, CL the net force normal to it, Cm the nose-up
moment about the centre of gravity x_cg(m_prop); on q S and q S c. Omitted: spillage
(additive) drag, internal and plume-wetted friction, real-gas effects.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from altraj.common.atmosphere import GAMMA, R_AIR, atmosphere
from altraj.common.domain import IDX_CM, N_Y, N_Z, Z_NAMES, Domain, OutOfDomainError
from altraj.common.vehicle import VEHICLE, Vehicle
from altraj.worker.models import gasdynamics as gd

CP_AIR = GAMMA * R_AIR / (GAMMA - 1.0)  # specific heat at constant pressure [J/(kg K)]
CAPTURE_SMOOTHING = 0.05  # width of the capture switch, fraction of the lip depth [-]

# Domain of definition (MODEL.md): h [m], M, alpha [deg], delta [deg], far, m_prop [kg].
_LOWER = (15_000.0, 4.0, -4.0, -20.0, 0.0, 0.0)
_UPPER_NO_PROP = (40_000.0, 10.0, 10.0, 20.0, 0.04)


def model_domain(vehicle: Vehicle = VEHICLE) -> Domain:
    """The model's input box; m_prop is bounded by the vehicle's tank capacity."""
    return Domain(_LOWER, (*_UPPER_NO_PROP, vehicle.propellant_mass_kg))


# --------------------------------------------------------------------------- geometry


class Point(NamedTuple):
    x: float  # aft of the nose [m]
    z: float  # above the nose [m]


@dataclass(frozen=True)
class Panel:
    """A straight wetted surface from ``start`` to ``end`` (start upstream), of ``width``
    [m] across the flow; ``upper`` if the flow wets its upper side."""

    start: Point
    end: Point
    width: float
    upper: bool

    @property
    def length(self) -> float:
        return math.hypot(self.end.x - self.start.x, self.end.z - self.start.z)

    @property
    def tangent(self) -> tuple[float, float]:
        """Unit vector from start to end (downstream)."""
        ell = self.length
        return (self.end.x - self.start.x) / ell, (self.end.z - self.start.z) / ell

    @property
    def normal(self) -> tuple[float, float]:
        """Outward unit normal (into the flow)."""
        tx, tz = self.tangent
        return (-tz, tx) if self.upper else (tz, -tx)


@dataclass(frozen=True)
class Geometry:
    """Body-frame outline derived from the vehicle constants (computed once)."""

    upper: Panel  # nose to tail
    ramp: Panel  # nose to inlet face (lower forebody)
    cowl: Panel  # cowl lip to nozzle exit (underside)
    aftbody: Panel  # nozzle exit (top) to tail: the external nozzle
    lip: Point  # cowl lip
    engine_inlet: Point  # centre of the inlet face
    engine_exit: Point  # centre of the nozzle exit plane


def build_geometry(v: Vehicle) -> Geometry:
    """The [BD07] outline: nose N, inlet corner A (end of the ramp), cowl lip C below A,
    nozzle exit top B and cowl end D, tail T on the upper surface."""
    nose = Point(0.0, 0.0)
    corner = Point(v.forebody_length_m, -v.forebody_length_m * math.tan(v.ramp_angle_rad))
    exit_x = v.forebody_length_m + v.engine_length_m
    lip = Point(corner.x, corner.z - v.inlet_height_m)
    exit_top = Point(exit_x, corner.z)
    tail = Point(v.length_m, v.length_m * math.tan(v.upper_angle_rad))
    axis_z = corner.z - 0.5 * v.inlet_height_m
    return Geometry(
        upper=Panel(nose, tail, v.span_m, upper=True),
        ramp=Panel(nose, corner, v.span_m, upper=False),
        cowl=Panel(lip, Point(exit_x, lip.z), v.span_m, upper=False),
        aftbody=Panel(exit_top, tail, v.span_m, upper=False),
        lip=lip,
        engine_inlet=Point(corner.x, axis_z),
        engine_exit=Point(exit_x, axis_z),
    )


# --------------------------------------------------------------------------- flow pieces


class FreeStream(NamedTuple):
    mach: float
    pressure: float  # [Pa]
    temperature: float  # [K]
    density: float  # [kg/m^3]
    velocity: float  # [m/s]


class Load(NamedTuple):
    """Force (body frame) [N] and nose-up moment about the c.g. [N m]."""

    fx: float
    fz: float
    my: float


def _load_at(fx: float, fz: float, point: Point, cg: Point) -> Load:
    """A force applied at ``point``; nose-up moment = r_z F_x - r_x F_z (x aft, z up)."""
    return Load(fx, fz, (point.z - cg.z) * fx - (point.x - cg.x) * fz)


def _deflection(panel: Panel, alpha: float) -> float:
    """Angle [rad] by which the panel turns the free stream (> 0 compression); the free
    stream runs along (cos alpha, sin alpha) in the body frame."""
    ux, uz = math.cos(alpha), math.sin(alpha)
    tx, tz = panel.tangent
    nx, nz = panel.normal
    return math.atan2(-(ux * nx + uz * nz), ux * tx + uz * tz)


def skin_friction(
    pressure: float, temperature: float, mach: float, length: float, wall_temperature: float
) -> float:
    """Mean turbulent wall shear stress [Pa] on a plate of ``length`` [m] at edge state
    (p [Pa], T [K], M): Eckert's reference temperature
    T*/T_e = 1 + 0.032 M_e^2 + 0.58 (T_w/T_e - 1) (Eckert, J. Aeronaut. Sci. 22, 1955),
    Sutherland viscosity at T*, and the Schlichting mean skin friction
    c_f = 0.074 Re*^-0.2 applied to tau = c_f rho* u_e^2 / 2."""
    u = mach * math.sqrt(GAMMA * R_AIR * temperature)
    t_ref = temperature * (
        1.0 + 0.032 * mach * mach + 0.58 * (wall_temperature / temperature - 1.0)
    )
    rho_ref = pressure / (R_AIR * t_ref)
    reynolds = rho_ref * u * length / gd.sutherland_viscosity(t_ref)
    return 0.074 * reynolds**-0.2 * 0.5 * rho_ref * u * u


def _panel_load(panel: Panel, gauge_pressure: float, shear: float, cg: Point) -> Load:
    """Uniform gauge pressure [Pa] and wall shear [Pa] on a panel, applied at its middle."""
    area = panel.length * panel.width
    tx, tz = panel.tangent
    nx, nz = panel.normal
    fx = (-gauge_pressure * nx + shear * tx) * area
    fz = (-gauge_pressure * nz + shear * tz) * area
    middle = Point(0.5 * (panel.start.x + panel.end.x), 0.5 * (panel.start.z + panel.end.z))
    return _load_at(fx, fz, middle, cg)


def _freestream_panel_load(
    panel: Panel,
    fs: FreeStream,
    theta: float,
    wall_t: float,
    cg: Point,
    edge: gd.SurfaceFlow | None = None,
) -> Load:
    """Shock-expansion pressure and skin friction on a panel that turns the free stream
    by ``theta`` [rad]; ``edge``, if given, replaces the shock-expansion edge state."""
    if edge is None:
        edge = gd.surface_flow(fs.mach, theta)
    p_edge = fs.pressure * edge.pressure_ratio
    shear = skin_friction(
        p_edge, fs.temperature * edge.temperature_ratio, edge.mach, panel.length, wall_t
    )
    return _panel_load(panel, p_edge - fs.pressure, shear, cg)


def _elevator_load(fs: FreeStream, alpha: float, delta: float, v: Vehicle, cg: Point) -> Load:
    """Flat-plate elevator at body incidence delta (trailing edge down): its lower side
    turns the flow by alpha + delta, its upper side by -(alpha + delta)."""
    hinge = Point(v.elevator_x_fraction * v.length_m, v.elevator_z_m)
    half = Point(
        0.5 * v.elevator_chord_m * math.cos(delta), -0.5 * v.elevator_chord_m * math.sin(delta)
    )
    start = Point(hinge.x - half.x, hinge.z - half.z)
    end = Point(hinge.x + half.x, hinge.z + half.z)
    width = v.elevator_area_m2 / v.elevator_chord_m
    total = Load(0.0, 0.0, 0.0)
    for side_up, theta in ((False, alpha + delta), (True, -(alpha + delta))):
        panel = Panel(start, end, width, upper=side_up)
        load = _freestream_panel_load(panel, fs, theta, v.wall_temperature_k, cg)
        total = Load(total.fx + load.fx, total.fz + load.fz, total.my + load.my)
    return total


# --------------------------------------------------------------------------- engine


class EngineResult(NamedTuple):
    mdot_air: float  # captured air [kg/s]
    load: Load  # internal force and moment on the vehicle
    exit_pressure: float  # nozzle exit static pressure [Pa]
    entry: FlowState  # combustor entry
    combustion: Combustion


def capture_height(
    lip_x_w: float, lip_depth_w: float, ramp_deflection: float, beta: float
) -> float:
    """Free-stream height [m] of the captured stream tube, shock-on-lip logic (MODEL.md).

    Lip at (x_w, depth below the nose) in wind axes, ramp shock at wave angle beta. If the
    shock passes below the lip the flow spills: the lip streamline, parallel to the ramp
    behind the shock, meets the shock at distance s = (d_w - x_w tan d)/(sin b - cos b tan d)
    from the nose and h = s sin b; otherwise h = d_w. The spillage branch exceeds d_w
    whenever the shock enters the cowl, so h = min(d_w, h_spill), smoothed (C^inf).
    """
    tan_d = math.tan(ramp_deflection)
    s = (lip_depth_w - lip_x_w * tan_d) / (math.sin(beta) - math.cos(beta) * tan_d)
    return gd.smooth_min(lip_depth_w, s * math.sin(beta), CAPTURE_SMOOTHING * lip_depth_w)


def _isentropic_area_change(mach: float, area_ratio: float) -> tuple[float, float, float]:
    """Supersonic isentropic flow through an area change A2/A1 = ``area_ratio``:
    A2/A* = (A2/A1) A1/A*(M1) [NACA1135]; returns M2, p2/p1, T2/T1."""
    m2 = gd.supersonic_mach_from_area_ratio(area_ratio * gd.area_ratio(mach))
    t21 = gd.temperature_ratio_total(mach) / gd.temperature_ratio_total(m2)
    return m2, t21 ** (GAMMA / (GAMMA - 1.0)), t21


class FlowState(NamedTuple):
    mach: float
    pressure: float  # [Pa]
    temperature: float  # [K]


def inlet_compression(station1: FlowState, v: Vehicle) -> FlowState:
    """Combustor-entry state behind the inlet's internal shocks.

    Station 1 flows along the forebody ramp (turned by its angle from the engine axis).
    Each internal ramp turns it further by its angle through an oblique shock, and the
    cowl shock turns it back onto the engine axis (by the ramp angle plus the sum of the
    internal ones), [NACA1135] oblique-shock jumps throughout.
    """
    m, p, t = station1
    turns = (*v.inlet_ramp_angles_rad, v.ramp_angle_rad + sum(v.inlet_ramp_angles_rad))
    for turn in turns:
        s = gd.oblique_shock(m, turn)
        m, p, t = s.mach, p * s.pressure_ratio, t * s.temperature_ratio
    return FlowState(m, p, t)


def ignition_efficiency(entry_temperature: float, v: Vehicle) -> float:
    """Fraction of the injected fuel that burns [-]: combustor_efficiency times the logistic
    1 / (1 + exp(-(T3 - T_ign) / width)) of the combustor-entry static temperature T3 [K].

    Smooth on purpose: the ignition delay of hydrogen-air falls exponentially with
    temperature (Arrhenius), so the fraction burnt within the residence time rises
    steeply but smoothly (see :class:`~altraj.common.vehicle.Vehicle` for the constants).
    """
    x = (entry_temperature - v.ignition_temperature_k) / v.ignition_width_k
    return v.combustor_efficiency * 0.5 * (1.0 + math.tanh(0.5 * x))  # the logistic, no overflow


class CombustorSweep(NamedTuple):
    exit: FlowState  # combustor exit
    peak_tt_ratio: float  # largest segment-exit Tt/Tt* [-]; > 1: thermally choked


def _combustor_sweep(entry: FlowState, d_tt: float, v: Vehicle) -> CombustorSweep:
    """The divergent combustor with a total-temperature rise ``d_tt`` [K].

    A single constant-area Rayleigh duct cannot raise Tt by more than a factor
    1/(Tt/Tt*(M_in)), short of what far ~ 0.02 releases; real scramjet combustors diverge.
    The combustor is ``combustor_segments`` constant-area Rayleigh segments, each adding an
    equal share of d_tt, separated by equal isentropic area steps whose product is
    ``combustor_area_ratio``. In a segment Tt/Tt* rises in proportion to Tt [NACA1135].
    If a segment's exit Tt/Tt* would exceed 1 (thermal choking), the sweep stops there and
    reports it in ``peak_tt_ratio`` (> 1) with the entry state as a placeholder exit.
    """
    n = v.combustor_segments
    step = v.combustor_area_ratio ** (1.0 / (n - 1)) if n > 1 else 1.0
    m, p, t = entry
    peak = 0.0
    for k in range(n):
        if k > 0:
            m, p21, t21 = _isentropic_area_change(m, step)
            p, t = p * p21, t * t21
        tt = t * gd.temperature_ratio_total(m)
        r_out = gd.rayleigh_total_temperature_ratio(m) * (1.0 + d_tt / (n * tt))
        peak = max(peak, r_out)
        if r_out > 1.0:
            return CombustorSweep(entry, peak)
        m_out = gd.rayleigh_supersonic_mach(r_out)
        p *= gd.rayleigh_pressure_ratio(m_out) / gd.rayleigh_pressure_ratio(m)
        t *= gd.rayleigh_temperature_ratio(m_out) / gd.rayleigh_temperature_ratio(m)
        m = m_out
    return CombustorSweep(FlowState(m, p, t), peak)


CHOKE_BISECTIONS = 200  # bound on the halvings; ~60 reach adjacent doubles


def choking_heat(entry: FlowState, v: Vehicle, d_tt_max: float) -> float:
    """The largest total-temperature rise [K] up to ``d_tt_max`` the combustor takes without
    thermal choking (every segment's exit Tt/Tt* <= 1), by bisection to adjacent doubles
    (the peak Tt/Tt* grows monotonically with the heat added), so the answer does not
    depend on the bracket."""
    lo, hi = 0.0, d_tt_max
    if _combustor_sweep(entry, hi, v).peak_tt_ratio <= 1.0:
        return hi
    for _ in range(CHOKE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if _combustor_sweep(entry, mid, v).peak_tt_ratio <= 1.0:
            lo = mid
        else:
            hi = mid
    return lo


def choking_far(entry: FlowState, v: Vehicle) -> float:
    """The injected fuel-to-air ratio [-] whose burning fuel just chokes the combustor
    (inf if none does: no ignition). The heat wanted, eta far H / (cp (1 + far)), equals
    the choking heat dTt_c when far / (1 + far) = Q = dTt_c cp / (eta H), so
    far = Q / (1 - Q)."""
    eta = ignition_efficiency(entry.temperature, v)
    if eta <= 0.0:
        return math.inf
    ceiling = eta * v.fuel_heating_value_j_kg / CP_AIR  # the heat of far -> infinity
    q = choking_heat(entry, v, ceiling) * CP_AIR / (eta * v.fuel_heating_value_j_kg)
    return math.inf if q >= 1.0 else q / (1.0 - q)


class Combustion(NamedTuple):
    """What the combustor did: heat wanted and burnt as total-temperature rises [K], the
    ignition efficiency [-], the peak Tt/Tt* of the heat wanted (> 1: the heat burnt was
    capped at thermal choking) and the nozzle exit state."""

    ignition_efficiency: float
    d_tt_wanted: float
    d_tt_burnt: float
    wanted_tt_ratio: float
    nozzle_exit: FlowState

    @property
    def choked(self) -> bool:
        return self.wanted_tt_ratio > 1.0


def combustor_and_nozzle(entry: FlowState, far: float, v: Vehicle) -> Combustion:
    """Heat release, the divergent combustor and the isentropic internal nozzle.

    The fuel that burns releases dTt = eta far H / (cp (1 + far)) [MODEL.md] with eta from
    :func:`ignition_efficiency`. Thermal choking is a limit, not a smooth cap: the heat
    that would raise a segment past Tt/Tt* = 1 is not released (:func:`choking_heat`); the
    fuel is still injected and carried through (mass flow (1 + far) mdot_air). Outputs
    are smooth in far up to that limit and have a kink there (docs/model.md, "Regime
    boundaries"). The nozzle expands by ``nozzle_area_ratio``.
    """
    eta = ignition_efficiency(entry.temperature, v)
    wanted = eta * far * v.fuel_heating_value_j_kg / (CP_AIR * (1.0 + far))
    sweep = _combustor_sweep(entry, wanted, v)
    burnt = wanted
    if sweep.peak_tt_ratio > 1.0:
        burnt = choking_heat(entry, v, wanted)
        exit_state = _combustor_sweep(entry, burnt, v).exit
    else:
        exit_state = sweep.exit
    m_e, p21, t21 = _isentropic_area_change(exit_state.mach, v.nozzle_area_ratio)
    nozzle = FlowState(m_e, exit_state.pressure * p21, exit_state.temperature * t21)
    return Combustion(eta, wanted, burnt, sweep.peak_tt_ratio, nozzle)


def ramp_shock_from_pressure_ratio(mach: float, pressure_ratio: float) -> gd.ShockState:
    """The forebody-ramp shock state with a given p2/p1 (e.g. from CFD) at free-stream Mach.

    Its wave angle inverts the normal-shock pressure jump
    (:func:`~altraj.worker.models.gasdynamics.wave_angle_from_pressure_ratio`, [NACA1135]), and
    the rest of the state follows from that angle (Rankine-Hugoniot,
    :func:`~altraj.worker.models.gasdynamics.shock_state_from_wave_angle`); with the theory's
    own p2/p1 this is :func:`~altraj.worker.models.gasdynamics.oblique_shock` to rounding.
    """
    beta = gd.wave_angle_from_pressure_ratio(mach, pressure_ratio)
    return gd.shock_state_from_wave_angle(mach, beta)


def _engine(
    fs: FreeStream,
    alpha: float,
    far: float,
    v: Vehicle,
    geo: Geometry,
    cg: Point,
    ramp_shock: gd.ShockState | None = None,
) -> EngineResult:
    """Captured air, and the engine's force as the change of its momentum flux.

    Station 1 (inlet face, behind the ramp shock, flowing along the ramp), station 2
    (combustor entry, behind the internal ramp shocks and the cowl shock that turns the
    flow to the engine axis, :func:`inlet_compression`), e (nozzle exit). With
    J = mdot u + (p - p_inf) A, the force on the vehicle is J_1 e_ramp - J_e e_x (the
    [BD07] engine force in vector form: the internal ramps and the combustor walls are
    inside the control volume), J_1 applied at the inlet face and J_e at the exit plane,
    both on the engine axis. ``ramp_shock`` replaces the
    oblique-shock theory's forebody shock (station 1 and the capture geometry).
    """
    tau = v.ramp_angle_rad
    deflection = tau + alpha
    s1 = gd.oblique_shock(fs.mach, deflection) if ramp_shock is None else ramp_shock
    ca, sa = math.cos(alpha), math.sin(alpha)
    lip_x_w = geo.lip.x * ca + geo.lip.z * sa
    lip_depth_w = geo.lip.x * sa - geo.lip.z * ca
    mdot = (
        fs.density
        * fs.velocity
        * v.span_m
        * capture_height(lip_x_w, lip_depth_w, deflection, s1.beta)
    )

    p1 = fs.pressure * s1.pressure_ratio
    t1 = fs.temperature * s1.temperature_ratio
    u1 = s1.mach * math.sqrt(GAMMA * R_AIR * t1)
    area1 = mdot * R_AIR * t1 / (p1 * u1)
    entry = inlet_compression(FlowState(s1.mach, p1, t1), v)
    m2, p2, t2 = entry
    area2 = mdot * R_AIR * t2 / (p2 * m2 * math.sqrt(GAMMA * R_AIR * t2))

    combustion = combustor_and_nozzle(entry, far, v)
    m_e, p_e, t_e = combustion.nozzle_exit
    u_e = m_e * math.sqrt(GAMMA * R_AIR * t_e)
    j1 = mdot * u1 + (p1 - fs.pressure) * area1
    area_e = v.combustor_area_ratio * v.nozzle_area_ratio * area2
    j_e = mdot * (1.0 + far) * u_e + (p_e - fs.pressure) * area_e
    inlet = _load_at(j1 * math.cos(tau), -j1 * math.sin(tau), geo.engine_inlet, cg)
    outlet = _load_at(-j_e, 0.0, geo.engine_exit, cg)
    load = Load(inlet.fx + outlet.fx, inlet.fz + outlet.fz, inlet.my + outlet.my)
    return EngineResult(mdot, load, p_e, entry, combustion)


def _decay_integrals(ratio: float) -> tuple[float, float]:
    """For p(s)/p_e = 1/(1 + s (r - 1)) on s in [0, 1], r = p_e/p_inf: the mean of p/p_e,
    F = ln(r)/(r - 1), and its first moment G = int_0^1 s p/p_e ds = (1 - F)/(r - 1);
    series near r = 1 where both are 0/0 (F = 1 - x/2 + x^2/3, G = 1/2 - x/3 + x^2/4)."""
    x = ratio - 1.0
    if abs(x) < 1e-4:
        return 1.0 - x / 2.0 + x * x / 3.0, 0.5 - x / 3.0 + x * x / 4.0
    f = math.log(ratio) / x
    return f, (1.0 - f) / x


def _aftbody_load(panel: Panel, p_exit: float, p_inf: float, cg: Point) -> Load:
    """External-nozzle load: exhaust pressure decaying from p_e at the nozzle exit to
    p_inf at the tail, p(s)/p_e = 1/(1 + (s/L_a)(p_e/p_inf - 1)), integrated in closed
    form. With sigma = s/L_a, the gauge pressure has the mean I0 = p_e F - p_inf and the
    first moment I1 = p_e G - p_inf/2; the moment is that of I0 at the panel start plus
    that of I1 times the panel's extent."""
    mean, first_moment = _decay_integrals(p_exit / p_inf)
    i0 = p_exit * mean - p_inf
    i1 = p_exit * first_moment - 0.5 * p_inf
    area = panel.length * panel.width
    nx, nz = panel.normal
    at_start = _load_at(-i0 * nx * area, -i0 * nz * area, panel.start, cg)
    dx, dz = panel.end.x - panel.start.x, panel.end.z - panel.start.z
    extra = i1 * area * (-dz * nx + dx * nz)
    return Load(at_start.fx, at_start.fz, at_start.my + extra)


# --------------------------------------------------------------------------- the model


IGNITED_FRACTION = 0.5  # ignition efficiency / combustor_efficiency above which it burns


class EngineState(NamedTuple):
    """The engine at one point (:meth:`RepresentativeModel.engine_state`)."""

    entry_mach: float  # combustor entry Mach number [-]
    entry_pressure_pa: float  # combustor entry static pressure [Pa]
    entry_temperature_k: float  # combustor entry static temperature [K]
    ignition_efficiency: float  # fraction of the injected fuel's heat released [-]
    wanted_tt_ratio: float  # peak Tt/Tt* the burning fuel asks for [-]; > 1: choked
    burnt_fraction: float  # heat released / heat the burning fuel would release [-]
    thrust_n: float  # internal engine force along the engine axis, forward [N]
    mdot_air_kg_s: float  # captured air [kg/s]
    choking_far: float  # injected far at which the combustor chokes thermally [-]

    @property
    def choked(self) -> bool:
        """Thermally choked: part of the heat is not released (the limit of docs/model.md)."""
        return self.wanted_tt_ratio > 1.0

    def started(self, vehicle: Vehicle) -> bool:
        """Burning and not choked: the started, supersonic-combustion regime."""
        burning = self.ignition_efficiency > IGNITED_FRACTION * vehicle.combustor_efficiency
        return burning and not self.choked


def _sum(loads: list[Load]) -> Load:
    return Load(sum(ld.fx for ld in loads), sum(ld.fz for ld in loads), sum(ld.my for ld in loads))


class RepresentativeModel:
    """The exact model of the example study, an ``AeroProvider``.

    ``cost_s`` [s] is an artificial cost slept once per evaluated point, so that
    wall-clock studies (pool size, asynchronous infill) mean something.
    """

    def __init__(self, vehicle: Vehicle = VEHICLE, cost_s: float = 0.0) -> None:
        if not cost_s >= 0.0:
            raise ValueError(f"cost_s must be >= 0 seconds, got {cost_s}")
        self.vehicle = vehicle
        self.cost_s = float(cost_s)
        self.geometry = build_geometry(vehicle)
        self.domain = model_domain(vehicle)

    def check(self, z: tuple[float, ...]) -> None:
        """Raise :class:`OutOfDomainError` (naming the variable) for z outside the domain;
        NaN is outside."""
        if len(z) != N_Z:
            raise ValueError(f"z must have {N_Z} values {Z_NAMES}, got {len(z)}")
        for name, value, lo, hi in zip(
            Z_NAMES, z, self.domain.lower, self.domain.upper, strict=True
        ):
            if not lo <= value <= hi:
                raise OutOfDomainError(name, value, lo, hi)

    def evaluate_point(
        self,
        z: NDArray[np.float64] | tuple[float, ...],
        *,
        ramp_pressure_ratio: float | None = None,
    ) -> NDArray[np.float64]:
        """z (6,) -> y (4,) = (CD, CL, Cm, mdot_air [kg/s]); see the module docstring.

        ``ramp_pressure_ratio``: p2/p1 of the forebody-ramp shock (deflection = ramp angle
        + alpha) from elsewhere, e.g. CFD, instead of oblique-shock theory; the ramp
        panel pressure and the inlet's station 1 and capture use the shock state derived
        from it (:func:`ramp_shock_from_pressure_ratio`). ValueError if no shock at this
        Mach number has that ratio.
        """
        zf = tuple(float(x) for x in np.asarray(z, dtype=float).reshape(-1))
        self.check(zf)
        ramp = None
        if ramp_pressure_ratio is not None:
            ramp = ramp_shock_from_pressure_ratio(zf[1], float(ramp_pressure_ratio))
        if self.cost_s > 0.0:
            time.sleep(self.cost_s)
        return np.array(self._coefficients(*zf, ramp_shock=ramp))

    def evaluate(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 6) -> (n, 4), one :meth:`evaluate_point` per row."""
        rows = np.atleast_2d(np.asarray(z, dtype=float))
        out = np.empty((rows.shape[0], N_Y))
        for i, row in enumerate(rows):
            out[i] = self.evaluate_point(row)
        return out

    def pitching_moment(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 6) -> (n,) Cm about the centre of gravity."""
        return self.evaluate(z)[:, IDX_CM]

    def engine_state(self, z: NDArray[np.float64] | tuple[float, ...]) -> EngineState:
        """The engine's operating point at z (6,): combustor-entry conditions, ignition,
        thermal choking and thrust (the regime flags of docs/model.md)."""
        zf = tuple(float(x) for x in np.asarray(z, dtype=float).reshape(-1))
        self.check(zf)
        h, mach, alpha_deg, _, far, m_prop = zf
        air = atmosphere(h)
        velocity = mach * air.speed_of_sound_m_s
        fs = FreeStream(mach, air.pressure_pa, air.temperature_k, air.density_kg_m3, velocity)
        cg = Point(*self.vehicle.cg_m(m_prop))
        engine = _engine(fs, math.radians(alpha_deg), far, self.vehicle, self.geometry, cg)
        c = engine.combustion
        return EngineState(
            entry_mach=engine.entry.mach,
            entry_pressure_pa=engine.entry.pressure,
            entry_temperature_k=engine.entry.temperature,
            ignition_efficiency=c.ignition_efficiency,
            wanted_tt_ratio=c.wanted_tt_ratio,
            burnt_fraction=c.d_tt_burnt / c.d_tt_wanted if c.d_tt_wanted > 0 else 1.0,
            thrust_n=-engine.load.fx,
            mdot_air_kg_s=engine.mdot_air,
            choking_far=choking_far(engine.entry, self.vehicle),
        )

    def _coefficients(
        self,
        h: float,
        mach: float,
        alpha_deg: float,
        delta_deg: float,
        far: float,
        m_prop: float,
        *,
        ramp_shock: gd.ShockState | None = None,
    ) -> tuple[float, float, float, float]:
        v, geo = self.vehicle, self.geometry
        air = atmosphere(h)
        velocity = mach * air.speed_of_sound_m_s
        q = 0.5 * air.density_kg_m3 * velocity * velocity
        fs = FreeStream(mach, air.pressure_pa, air.temperature_k, air.density_kg_m3, velocity)
        alpha, delta = math.radians(alpha_deg), math.radians(delta_deg)
        cg = Point(*v.cg_m(m_prop))
        wall = v.wall_temperature_k
        engine = _engine(fs, alpha, far, v, geo, cg, ramp_shock)
        ramp_edge = None
        if ramp_shock is not None:
            ramp_edge = gd.SurfaceFlow(
                ramp_shock.pressure_ratio, ramp_shock.temperature_ratio, ramp_shock.mach
            )
        total = _sum(
            [
                _freestream_panel_load(p, fs, _deflection(p, alpha), wall, cg, edge)
                for p, edge in ((geo.upper, None), (geo.ramp, ramp_edge), (geo.cowl, None))
            ]
            + [
                engine.load,
                _aftbody_load(geo.aftbody, engine.exit_pressure, fs.pressure, cg),
                _elevator_load(fs, alpha, delta, v, cg),
            ]
        )
        ca, sa = math.cos(alpha), math.sin(alpha)
        qs = q * v.reference_area_m2
        drag = total.fx * ca + total.fz * sa
        lift = -total.fx * sa + total.fz * ca
        return drag / qs, lift / qs, total.my / (qs * v.mean_chord_m), engine.mdot_air


_DEFAULT_MODEL = RepresentativeModel()


def evaluate_point(
    z: NDArray[np.float64] | tuple[float, ...], *, ramp_pressure_ratio: float | None = None
) -> NDArray[np.float64]:
    """z (6,) -> y (4,) with the default vehicle and no artificial cost; raises
    :class:`altraj.common.domain.OutOfDomainError` outside the domain. ``ramp_pressure_ratio``:
    see :meth:`RepresentativeModel.evaluate_point`."""
    return _DEFAULT_MODEL.evaluate_point(z, ramp_pressure_ratio=ramp_pressure_ratio)
