"""Linearised trajectory error estimate: forward sensitivities of the trajectory to the
surrogate's outputs, combined with the GP predictive covariance.

Model. The surrogate trajectory flies the GP means mu(z). The exact code is
mu + e, e the GP's error, a Gaussian process with the (calibrated) posterior
covariance (:mod:`altraj.orchestrator.core.calibration`). To first order in e the
trajectory error dx(t) obeys the variational equation along the mean trajectory

    dx' = A(t) dx + B(t) e(z(t)),     dx(0) = 0,

with A = df/dx and B = df/dy the Jacobians of the *trimmed* right-hand side
f(t, x; y) (:class:`~altraj.orchestrator.core.dynamics.TrimmedDynamics`): an error in
Cm moves the trimmed elevator by -e_Cm / (dCm/ddelta) (implicit function theorem),
which changes CD, CL and mdot_air through their own delta dependence. Both
Jacobians come from forward differences of the dynamics' own right-hand side at a
*given* elevator (:meth:`TrimmedDynamics.rates_rows`) and of the trim residual Cm,
with the trim differentiated by the implicit function theorem (:func:`_jacobians`):
the derivatives of differencing the re-trimmed right-hand side, without re-trimming
per perturbation, and every perturbed row of every node in one provider evaluation.
The nodes are trimmed together (:meth:`ElevatorTrim.solve_rows`). Whatever the
physics inside the dynamics, the Cm-through-the-trim path is differentiated as the
dynamics use it (Cangelosi & Heinkenschloss, SIAM J. Sci. Comput. 2025, Sec. 3:
sensitivities of the states to the surrogate outputs along the trajectory).

Discretisation. On nodes t_0 = 0 < ... < t_N = t_end spaced at most
:data:`NODE_SPACING_S` apart, e is represented by its values e_k = e(z(t_k)),
linear in between; the sensitivities S_i = d dx(t_i) / d e (5 x 4(N+1) per node)
follow from the variational equation by one classical RK4 step per interval with A
and B linear in between (exact for the linear ODE to O(h^2 |A'|), h / tau <= 0.5 for
the fastest mode of the example ascent, the flight-path angle's tau ~ 8 s). The node
states come from the trajectory's dense output (Dormand-Prince quartic), or from
the cubic Hermite interpolant of the accepted steps when it kept none. Then
dx(t_i) = S_i e, and with C_j the posterior covariance of output j at the node inputs,

    Cov(dq(t_i), dq(t_l)) = sum_j R_q,j[i] C_j R_q,j[l]^T

for q = h (dh = dr) and Mach (dM = dv / a - v a'(h) dh / a^2). The same propagators
carry the trajectory's own integration error, forced by the defect of its continuous
solution (:func:`~altraj.orchestrator.core.integration_error.defect_error`), which
enters the covariance as a rank-one term.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from altraj.common.atmosphere import atmosphere as standard_atmosphere
from altraj.common.domain import IDX_CD, IDX_CL, IDX_CM, IDX_DELTA, IDX_MDOT, N_Y
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.aero import AeroProvider
from altraj.orchestrator.core.calibration import HyperparameterMixture, mixture_covariance
from altraj.orchestrator.core.dynamics import (
    IDX_R,
    IDX_V,
    N_STATE,
    R_EARTH_M,
    Atmosphere,
    TrimmedDynamics,
)
from altraj.orchestrator.core.gp import GPBank, blas_policy
from altraj.orchestrator.core.integration_error import defect_error, rank_one_covariance
from altraj.orchestrator.core.loo_calibration import PREDICTIVE_CALIBRATIONS
from altraj.orchestrator.core.rk45 import DenseSolution
from altraj.orchestrator.core.trajectory import Trajectory

Array = NDArray[np.float64]

NODE_SPACING_S = 4.0
"""Largest spacing of the linearisation nodes [s] (module docstring). On the default
ascent 4 s and 2 s give sensitivities of the final state equal to 1e-4 (relative)."""
DELTA_STEP_DEG = 1e-5
"""Forward-difference step of the elevator [deg] (trim slope and df/ddelta): ~1e-6 of
its range, as :data:`STATE_STEPS` are of the states."""
STATE_STEPS = np.array([1.0, 1e-3, 1e-7, 1e-3, 1.0])
"""Forward-difference steps of r [m], v [m/s], gamma [rad], m [kg], downrange [m]:
~1e-7 of each state's size on an ascent (relative truncation ~1e-6)."""
OUTPUT_STEP_REL = 1e-6
"""Forward-difference step of each output, relative to its scale (training std)."""
ESTIMATED = ("h", "mach")
"""The estimated variables, in the order of the arrays below."""


@dataclass(frozen=True)
class Linearisation:
    """Sensitivities of a trajectory to its surrogate's outputs along it.

    ``t`` (N,) nodes [s], ``states`` (N, 5) and ``z`` (N, 6) there; ``rows`` (2, N, N, 4):
    d q(t_i) / d e_j(t_k) for q in :data:`ESTIMATED` (h [m], Mach [-]) per unit of
    output j (CD, CL, Cm [-], mdot_air [kg/s]); ``values`` (N, 2) h and Mach at the
    nodes; ``sensitivity`` (N, 5, N, 4) the same for all five states;
    ``integration_error`` (N, 2) the trajectory's own discretisation error in h and
    Mach at the nodes (:func:`~altraj.orchestrator.core.integration_error.defect_error`;
    None: not estimated).
    """

    t: Array
    states: Array
    z: Array
    sensitivity: Array
    rows: Array
    values: Array
    integration_error: Array | None = None


def _nodes(t: Array, spacing: float) -> Array:
    """The accepted step times refined so that no interval exceeds ``spacing`` [s]."""
    pieces = [t[:1]]
    for a, b in pairwise(t):
        n = max(1, int(np.ceil((b - a) / spacing - 1e-9)))
        pieces.append(np.linspace(a, b, n + 1)[1:])
    return np.concatenate(pieces)


def _hermite(t: Array, x: Array, f: Array) -> DenseSolution:
    """The cubic Hermite interpolant of states x (N, 5) with derivatives f (N, 5) at
    t (N,), as a :class:`DenseSolution` (coefficients of s, s^2, s^3 per interval)."""
    h = np.diff(t)[:, None]
    rise, f0, f1 = np.diff(x, axis=0), h * f[:-1], h * f[1:]
    coefficients = np.stack(
        [f0, 3 * rise - 2 * f0 - f1, -2 * rise + f0 + f1, np.zeros_like(rise)], axis=-1
    )
    return DenseSolution(t, x, coefficients)


def linearise(
    config: StudyConfig,
    provider: AeroProvider,
    trajectory: Trajectory,
    output_scale: Array,
    spacing: float = NODE_SPACING_S,
    atmosphere: Atmosphere = standard_atmosphere,
) -> Linearisation:
    """Sensitivities of ``trajectory`` (flown on ``provider``) to additive errors of the
    provider's outputs (module docstring). ``output_scale`` (4,) sets the difference
    step of each output (e.g. the bank's training std, original units)."""
    dynamics = TrimmedDynamics(config, provider, atmosphere)  # nodes trimmed as the steps
    t_steps, x_steps = trajectory.t, trajectory.states
    if len(t_steps) < 2:
        raise ValueError("a trajectory of one point has no sensitivities")
    nodes = _nodes(t_steps, spacing)
    solution = trajectory.dense
    if solution is None:
        f_steps = np.array([dynamics.rhs(t, x)[0] for t, x in zip(t_steps, x_steps, strict=True)])
        solution = _hermite(t_steps, x_steps, f_steps)
    x_nodes = solution(nodes)
    guess = np.interp(nodes, t_steps, trajectory.z[:, IDX_DELTA])
    z_nodes = dynamics.aero_inputs_rows(nodes, x_nodes, guess)[0]
    dynamics.trim.solve_rows(nodes, z_nodes, DELTA_STEP_DEG)
    delta = z_nodes[:, IDX_DELTA]
    A, B, f_nodes = _jacobians(dynamics, provider, nodes, x_nodes, delta, output_scale)
    P, G0, G1 = _propagators(nodes, A, B)
    S = _propagate(P, G0, G1)
    e = defect_error(dynamics, provider, solution, nodes, A, f_nodes, delta, P, DELTA_STEP_DEG)
    h = x_nodes[:, IDX_R] - R_EARTH_M
    a = np.array([atmosphere(v)[3] for v in h])
    da_dh = np.array([(atmosphere(v + 1.0)[3] - atmosphere(v - 1.0)[3]) / 2.0 for v in h])
    v = x_nodes[:, IDX_V]
    rows_h = S[:, IDX_R]
    mach_per_v, mach_per_h = 1.0 / a, -v * da_dh / a**2  # dM = dv / a - v a'(h) dh / a^2
    rows_mach = S[:, IDX_V] * mach_per_v[:, None, None] + mach_per_h[:, None, None] * rows_h
    values = np.column_stack([h, v / a])
    b = np.column_stack([e[:, IDX_R], e[:, IDX_V] * mach_per_v + mach_per_h * e[:, IDX_R]])
    return Linearisation(nodes, x_nodes, z_nodes, S, np.stack([rows_h, rows_mach]), values, b)


def _jacobians(
    dynamics: TrimmedDynamics,
    provider: AeroProvider,
    t: Array,
    x: Array,
    delta: Array,
    output_scale: Array,
) -> tuple[Array, Array, Array]:
    """A = df/dx (N, 5, 5) and B = df/dy (N, 5, 4) of the trimmed right-hand side at the
    nodes t (N,), states x (N, 5) and trimmed elevator delta (N,) [deg].

    With g(x, delta) = Cm(z(x, delta)) the trim residual and f~(x, delta, y) the
    right-hand side at a given delta, the trimmed f(x, e) = f~(x, delta*(x, e), mu + e)
    has, by the implicit function theorem (g + e_Cm = 0 along delta*),

        A = df~/dx - df~/ddelta (dg/dx) / (dg/ddelta),
        B_j = df~/dy_j (CD, CL, mdot_air),  B_Cm = -df~/ddelta / (dg/ddelta).

    df~/dx, df~/ddelta, dg/dx and dg/ddelta by forward differences (steps
    :data:`STATE_STEPS`, :data:`DELTA_STEP_DEG`) with one provider evaluation of all
    7N rows; df~/dy_j by forward differences of the rates alone (they are linear in
    y). The same derivatives as differencing the re-trimmed right-hand side, without
    re-trimming (and without its trim-tolerance noise). Also returns f (N, 5) itself
    there (the unperturbed rows)."""
    n = len(t)
    steps = np.concatenate([STATE_STEPS, [DELTA_STEP_DEG]])  # x columns, then delta
    xs = np.repeat(x[None], len(steps) + 1, axis=0)  # (7, N, 5): base, then one per step
    ds = np.repeat(delta[None], len(steps) + 1, axis=0)
    for c in range(N_STATE):
        xs[1 + c, :, c] += steps[c]
    ds[-1] += DELTA_STEP_DEG
    ts = np.tile(t, len(steps) + 1)
    z, rho = dynamics.aero_inputs_rows(ts, xs.reshape(-1, N_STATE), ds.reshape(-1))
    y = provider.evaluate(z)
    f = dynamics.rates_rows(xs.reshape(-1, N_STATE), z, y, rho).reshape(len(steps) + 1, n, N_STATE)
    g = y[:, IDX_CM].reshape(len(steps) + 1, n)
    df = (f[1:] - f[0]) / steps[:, None, None]  # (6, N, 5): d f / d (x_c or delta)
    dg = (g[1:] - g[0]) / steps[:, None]  # (6, N)
    dg_ddelta, df_ddelta = dg[-1], df[-1]  # (N,), (N, 5)
    A = np.transpose(df[:N_STATE], (1, 2, 0)) - np.einsum(
        "ia,ic->iac", df_ddelta / dg_ddelta[:, None], dg[:N_STATE].T
    )
    B = np.empty((n, N_STATE, N_Y))
    base_z, base_y, base_rho, base_f = z[:n], y[:n], rho[:n], f[0]
    out_steps = OUTPUT_STEP_REL * np.asarray(output_scale, dtype=float)
    for j in (IDX_CD, IDX_CL, IDX_MDOT):
        shifted = base_y.copy()
        shifted[:, j] += out_steps[j]
        B[:, :, j] = (dynamics.rates_rows(x, base_z, shifted, base_rho) - base_f) / out_steps[j]
    B[:, :, IDX_CM] = -df_ddelta / dg_ddelta[:, None]
    return A, B, base_f


def _propagators(t: Array, A: Array, B: Array) -> tuple[Array, Array, Array]:
    """The RK4 step of the linear variational equation on each interval of the nodes t
    (N,), which is linear in the state and in the two hat amplitudes of the interval:
    x_{i+1} = P_i x_i + G0_i e_i + G1_i e_{i+1}, P (N-1, 5, 5), G0 and G1 (N-1, 5, 4),
    the step applied to the identity (all intervals at once, :func:`_rk4_linear`)."""
    h = np.diff(t)[:, None, None]
    A0, A1 = A[:-1], A[1:]
    Am, Bm = 0.5 * (A0 + A1), 0.25 * (B[:-1] + B[1:])  # Bm: mid-interval forcing per hat
    zero_a, zero_b = np.zeros_like(A0), np.zeros_like(Bm)
    identity = np.broadcast_to(np.eye(N_STATE), A0.shape)
    P = _rk4_linear(h, A0, Am, A1, identity, (zero_a, zero_a, zero_a))
    G0 = _rk4_linear(h, A0, Am, A1, zero_b, (B[:-1], Bm, zero_b))
    G1 = _rk4_linear(h, A0, Am, A1, zero_b, (zero_b, Bm, B[1:]))
    return P, G0, G1


def _propagate(P: Array, G0: Array, G1: Array) -> Array:
    """S (N, 5, N, 4): the variational equation's response at each node to unit output
    errors at each node (hat functions), one RK4 step per interval (module docstring,
    :func:`_propagators`): one (5, 5) x (5, 4N) product per interval."""
    n = len(P) + 1
    S = np.zeros((n, N_STATE, n, N_Y))
    for i in range(n - 1):
        S[i + 1] = (P[i] @ S[i].reshape(N_STATE, -1)).reshape(N_STATE, n, N_Y)
        S[i + 1, :, i] += G0[i]
        S[i + 1, :, i + 1] += G1[i]
    return S


def _rk4_linear(
    h: Array, A0: Array, Am: Array, A1: Array, y: Array, forcing: tuple[Array, Array, Array]
) -> Array:
    """One classical RK4 step of y' = A(t) y + b(t) on every interval at once: A0, Am, A1
    (K, 5, 5) and the forcing b (K, 5, c) at the start, middle and end, y (K, 5, c)."""
    b0, bm, b1 = forcing
    k1 = A0 @ y + b0
    k2 = Am @ (y + 0.5 * h * k1) + bm
    k3 = Am @ (y + 0.5 * h * k2) + bm
    k4 = A1 @ (y + h * k3) + b1
    return y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


@dataclass(frozen=True)
class ErrorEstimate:
    """The linearised error of h [m] and Mach [-] at the nodes of ``linearisation``.

    ``output_covariance`` (4, N, N) is the surrogate outputs' error covariance at the
    node inputs (original units squared), ``covariance`` (2, N, N) that of h and Mach,
    ``discretisation`` (N, 2) the mean trajectory's own integration error in h and Mach
    when it is part of ``covariance`` (:mod:`~altraj.orchestrator.core.integration_error`).
    """

    linearisation: Linearisation
    output_covariance: Array
    covariance: Array
    discretisation: Array | None = None
    _quantiles: dict[tuple[float, int, int], Array] = dataclasses.field(
        default_factory=dict, repr=False, compare=False
    )

    @property
    def t(self) -> Array:
        return self.linearisation.t

    @property
    def values(self) -> Array:
        """(N, 2) the mean trajectory's h [m] and Mach [-] at the nodes."""
        return self.linearisation.values

    @property
    def sd(self) -> Array:
        """(N, 2) standard deviations of the h [m] and Mach [-] errors."""
        return np.sqrt(np.maximum(np.einsum("qii->iq", self.covariance), 0.0))

    @property
    def relative_sd(self) -> Array:
        """(N, 2) sd / |value| [-]."""
        return self.sd / np.abs(self.values)

    def mean_error_pct(self, confidence: float, draws: int = 2000, seed: int = 0) -> Array:
        """(2,) the ``confidence`` quantile of the mean relative error [%] over the nodes,
        mean_i |dq(t_i)| / |q(t_i)|, under dq ~ N(0, covariance), by ``draws`` Monte
        Carlo draws (relative quantile error ~1/sqrt(draws)). The nodes are nearly
        uniform in time, so this estimates the time-mean error of paper Fig. 13.
        Cached per (confidence, draws, seed)."""
        key = (confidence, draws, seed)
        if key in self._quantiles:
            return self._quantiles[key].copy()
        normals = _standard_normals(seed, draws, len(self.t))
        out = np.empty(len(ESTIMATED))
        with blas_policy():
            for q in range(len(ESTIMATED)):
                w, V = np.linalg.eigh(self.covariance[q])
                root = V * np.sqrt(np.maximum(w, 0.0))  # dq = u @ root.T, u ~ N(0, I)
                relative = (root / np.abs(self.values[:, q])[:, None]).T.astype(np.float32)
                error = np.mean(np.abs(normals[q] @ relative), axis=1)
                out[q] = 100.0 * np.quantile(error, confidence)
        self._quantiles[key] = out
        return out.copy()


@lru_cache(maxsize=4)
def _standard_normals(seed: int, draws: int, n: int) -> NDArray[np.float32]:
    """(2, draws, n) the standard normals of :meth:`ErrorEstimate.mean_error_pct` (the
    stream of ``default_rng(seed)``, one block per estimated variable), read-only and
    kept for the next estimate of the same size (drawing them cost more than the rest
    of the quantile). Single precision: the products' rounding (~1e-7 relative) is far
    below the quantile's Monte Carlo error (~1 / sqrt(draws))."""
    rng = np.random.default_rng(seed)
    out = np.stack([rng.standard_normal((draws, n)) for _ in ESTIMATED]).astype(np.float32)
    out.flags.writeable = False
    return out


def propagate_covariance(lin: Linearisation, output_covariance: Array) -> Array:
    """(2, N, N) covariance of the h and Mach errors from the outputs' (4, N, N)."""
    n = len(lin.t)
    cov = np.zeros((len(ESTIMATED), n, n))
    for q in range(len(ESTIMATED)):
        for j in range(N_Y):
            R = lin.rows[q, :, :, j]
            cov[q] += R @ output_covariance[j] @ R.T
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


def estimate_error(
    lin: Linearisation, output_covariance: Array, discretisation: Array | None = None
) -> ErrorEstimate:
    """Combine sensitivities with the output errors' covariance (4, N, N) at the nodes
    (original units squared; calibrated by the caller), plus the rank-one covariance of
    the trajectory's integration error ``discretisation`` (N, 2) when given."""
    covariance = propagate_covariance(lin, output_covariance)
    if discretisation is not None:
        covariance = covariance + rank_one_covariance(discretisation)
    return ErrorEstimate(lin, output_covariance, covariance, discretisation)


def surrogate_error(
    config: StudyConfig,
    bank: GPBank,
    trajectory: Trajectory,
    mixture: HyperparameterMixture | None,
) -> ErrorEstimate:
    """The error estimate of the mean ``trajectory`` flown on ``bank``: sensitivities on
    the bank's means, output covariance of the hyperparameter ``mixture``
    (:mod:`altraj.orchestrator.core.calibration`; None: plug-in) rescaled by the
    configured ``surrogate.predictive_calibration``
    (:mod:`altraj.orchestrator.core.loo_calibration`), and the trajectory's own
    integration error (:mod:`altraj.orchestrator.core.integration_error`)."""
    lin = linearise(config, bank, trajectory, bank.output_scale)
    calibration = PREDICTIVE_CALIBRATIONS.get(config.surrogate.predictive_calibration)(
        config.infill.initial_points
    )
    with blas_policy():
        covariance = mixture_covariance(bank, mixture, lin.z)
        covariance = calibration.calibrate(bank, mixture, lin.z, covariance)
        return estimate_error(lin, covariance, lin.integration_error)
