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
Jacobians are taken by forward differences of the real trimmed right-hand side
(trim tightened to :data:`FD_TRIM_TOL_DEG`), B by offsetting the provider's outputs,
so that the Cm-through-the-trim path is differentiated exactly as the dynamics use
it, whatever the physics (Cangelosi & Heinkenschloss, SIAM J. Sci. Comput. 2025,
Sec. 3: sensitivities of the states to the surrogate outputs along the trajectory).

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

for q = h (dh = dr) and Mach (dM = dv / a - v a'(h) dh / a^2).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from altraj.common.atmosphere import atmosphere as standard_atmosphere
from altraj.common.domain import N_Y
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
from altraj.orchestrator.core.gp import GPBank
from altraj.orchestrator.core.integration_error import discretisation_error, rank_one_covariance
from altraj.orchestrator.core.trajectory import Trajectory

Array = NDArray[np.float64]

NODE_SPACING_S = 4.0
"""Largest spacing of the linearisation nodes [s] (module docstring). On the default
ascent 4 s and 2 s give sensitivities of the final state equal to 1e-4 (relative)."""
FD_TRIM_TOL_DEG = 1e-9
"""Trim tolerance [deg] while differencing: far below the elevator shift of any step
(>= 1e-6 deg), loose enough that the warm-started Newton trim converges without a
bracketing fallback (1e-11 sent a quarter of the trims to Brent's method)."""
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
    nodes; ``sensitivity`` (N, 5, N, 4) the same for all five states.
    """

    t: Array
    states: Array
    z: Array
    sensitivity: Array
    rows: Array
    values: Array


class _OffsetProvider:
    """A provider whose outputs are ``inner``'s plus a constant offset (4,) (for B)."""

    def __init__(self, inner: AeroProvider, offset: Array) -> None:
        self.inner, self.offset = inner, offset

    def evaluate(self, z: Array) -> Array:
        return self.inner.evaluate(z) + self.offset

    def pitching_moment(self, z: Array) -> Array:
        return self.inner.pitching_moment(z) + self.offset[2]


def _nodes(t: Array, spacing: float) -> Array:
    """The accepted step times refined so that no interval exceeds ``spacing`` [s]."""
    pieces = [t[:1]]
    for a, b in pairwise(t):
        n = max(1, int(np.ceil((b - a) / spacing - 1e-9)))
        pieces.append(np.linspace(a, b, n + 1)[1:])
    return np.concatenate(pieces)


def _hermite(t: Array, x: Array, f: Array, nodes: Array) -> Array:
    """Cubic Hermite interpolant of states x (N, 5) with derivatives f (N, 5) at t (N,)."""
    k = np.clip(np.searchsorted(t, nodes, side="right") - 1, 0, len(t) - 2)
    h = t[k + 1] - t[k]
    s = ((nodes - t[k]) / h)[:, None]
    h = h[:, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * x[k] + h10 * h * f[k] + h01 * x[k + 1] + h11 * h * f[k + 1]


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
    tight = config.model_copy(
        update={
            "integrator": config.integrator.model_copy(update={"trim_tol_deg": FD_TRIM_TOL_DEG})
        }
    )
    dynamics = TrimmedDynamics(tight, provider, atmosphere)
    t_steps, x_steps = trajectory.t, trajectory.states
    if len(t_steps) < 2:
        raise ValueError("a trajectory of one point has no sensitivities")
    nodes = _nodes(t_steps, spacing)
    if trajectory.dense is not None:
        x_nodes = trajectory.dense(nodes)
    else:
        f_steps = np.array([dynamics.rhs(t, x)[0] for t, x in zip(t_steps, x_steps, strict=True)])
        x_nodes = _hermite(t_steps, x_steps, f_steps, nodes)
    n = len(nodes)
    A = np.empty((n, N_STATE, N_STATE))
    B = np.empty((n, N_STATE, N_Y))
    z_nodes = np.empty((n, 6))
    out_steps = OUTPUT_STEP_REL * np.asarray(output_scale, dtype=float)
    shifted = [
        TrimmedDynamics(tight, _OffsetProvider(provider, np.eye(N_Y)[j] * out_steps[j]), atmosphere)
        for j in range(N_Y)
    ]
    for i, (t, x) in enumerate(zip(nodes, x_nodes, strict=True)):
        f0, z0 = dynamics.rhs(t, x)
        z_nodes[i] = z0
        trim = dataclasses.replace(dynamics.trim_state)
        for c in range(N_STATE):
            dynamics.trim_state = dataclasses.replace(trim)
            A[i, :, c] = (dynamics.rhs(t, x + np.eye(N_STATE)[c] * STATE_STEPS[c])[0] - f0) / (
                STATE_STEPS[c]
            )
        for j, dyn in enumerate(shifted):
            dyn.trim_state = dataclasses.replace(trim)
            B[i, :, j] = (dyn.rhs(t, x)[0] - f0) / out_steps[j]
        dynamics.trim_state = trim
    S = _propagate(nodes, A, B)
    h = x_nodes[:, IDX_R] - R_EARTH_M
    a = np.array([atmosphere(v)[3] for v in h])
    da_dh = np.array([(atmosphere(v + 1.0)[3] - atmosphere(v - 1.0)[3]) / 2.0 for v in h])
    v = x_nodes[:, IDX_V]
    rows_h = S[:, IDX_R]
    rows_mach = S[:, IDX_V] / a[:, None, None] - (v * da_dh / a**2)[:, None, None] * rows_h
    values = np.column_stack([h, v / a])
    return Linearisation(nodes, x_nodes, z_nodes, S, np.stack([rows_h, rows_mach]), values)


def _propagate(t: Array, A: Array, B: Array) -> Array:
    """S (N, 5, N, 4): the variational equation's response at each node to unit output
    errors at each node (hat functions), one RK4 step per interval (module docstring)."""
    n = len(t)
    S = np.zeros((n, N_STATE, n, N_Y))
    Y = np.zeros((N_STATE, n, N_Y))
    zero = np.zeros((N_STATE, N_Y))
    for i in range(n - 1):
        h = t[i + 1] - t[i]
        m = i + 2  # blocks touched so far
        A0, A1 = A[i], A[i + 1]
        Am, Bm = 0.5 * (A0 + A1), 0.5 * (B[i] + B[i + 1])
        y = Y[:, :m]
        k1 = _rate(A0, y, i, B[i], zero)
        k2 = _rate(Am, y + 0.5 * h * k1, i, 0.5 * Bm, 0.5 * Bm)
        k3 = _rate(Am, y + 0.5 * h * k2, i, 0.5 * Bm, 0.5 * Bm)
        k4 = _rate(A1, y + h * k3, i, zero, B[i + 1])
        Y[:, :m] = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        S[i + 1] = Y
    return S


def _rate(A: Array, Y: Array, i: int, forcing_i: Array, forcing_next: Array) -> Array:
    """dY/dt = A Y + forcing on the hat functions of nodes i and i + 1."""
    out = np.einsum("ab,bkj->akj", A, Y)
    out[:, i] += forcing_i
    out[:, i + 1] += forcing_next
    return out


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
        rng = np.random.default_rng(seed)
        out = np.empty(len(ESTIMATED))
        with threadpool_limits(limits=1, user_api="blas"):
            self._error_quantiles(rng, draws, confidence, out)
        self._quantiles[key] = out
        return out.copy()

    def _error_quantiles(
        self, rng: np.random.Generator, draws: int, confidence: float, out: Array
    ) -> None:
        for q in range(len(ESTIMATED)):
            w, V = np.linalg.eigh(self.covariance[q])
            root = V * np.sqrt(np.maximum(w, 0.0))
            dq = rng.standard_normal((draws, len(w))) @ root.T
            error = np.mean(np.abs(dq) / np.abs(self.values[:, q]), axis=1)
            out[q] = 100.0 * np.quantile(error, confidence)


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
    (:mod:`altraj.orchestrator.core.calibration`; None: plug-in), and the trajectory's
    own integration error (:mod:`altraj.orchestrator.core.integration_error`)."""
    lin = linearise(config, bank, trajectory, bank.output_scale)
    b = discretisation_error(config, bank, lin.t, lin.values)
    with threadpool_limits(limits=1, user_api="blas"):
        return estimate_error(lin, mixture_covariance(bank, mixture, lin.z), b)
