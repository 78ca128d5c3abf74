"""The surrogate trajectory's own integration error: the error term the GP estimate omits.

Why. The linearised estimate (:mod:`~altraj.orchestrator.core.error_estimate`)
propagates the GPs' error, but the mean trajectory is an adaptive RK45 solution at the
study's tolerances, while the truth it is scored against is the exact model at the
reference tolerances (``integrator.reference_tolerance_factor`` times tighter,
:mod:`altraj.orchestrator.reference`). Measured on the example ascent (20 seeds, gp
studies, iterations 5 onward, docs/band.md): once the GPs are good the mean
trajectory's discretisation error (RMS 0.05 m in h) is as large as the GP part of the
error, and the nominal 90 % band held the truth at 80 % of the nodes after the
stagnation point, while the GP part alone (the truth minus the same surrogate flown at
the reference tolerances) was covered at 89 %; with this term, 94 %.

Model: the defect of the continuous solution (global error estimation by the defect,
Zadunaisky, Numer. Math. 27, 1976; Hairer, Norsett & Wanner, Solving ODEs I, Sec.
II.8 and the defect of a dense output, Sec. II.6; the forward form of Cao & Petzold,
SIAM J. Sci. Comput. 26, 2004). Let u(t) be the trajectory's continuous solution (the
Dormand-Prince dense output through the accepted steps) and x(t) the exact solution of
x' = f(t, x) on the same surrogate from the same initial state. With the defect
d(t) = u'(t) - f(t, u(t)), the global error e = x - u obeys exactly
e' = f(x) - f(u) - d, to first order

    e' = A(t) e - d(t),     e(0) = 0,

A = df/dx the Jacobian the estimate already has at its nodes. Per node interval
[t_i, t_i+1] (inside one accepted step)

    e_i+1 = P_i e_i - int Phi(t_i+1, s) d(s) ds,

P_i the interval's RK4 propagator of the variational equation
(:func:`~altraj.orchestrator.core.error_estimate._propagate`'s), and the integral by
4-point Gauss-Lobatto quadrature with Phi(t_i+1, s) = I + tau A + tau^2 A^2 / 2 (tau =
t_i+1 - s, A interpolated at the middle of [s, t_i+1]). The quadrature has to be exact
to degree 5: on a step the interpolant's error is h^5 c(sigma) F + O(h^6) with c a
polynomial of degree 5 vanishing at both ends (the step's own local error is O(h^6)),
so the defect's leading term h^4 c'(sigma) F integrates to zero over a step and a
rule of lower degree would leave an O(h^5) error above the O(h^6) it must resolve;
Lobatto's end points are the nodes, where f is already evaluated for the Jacobians,
so each interval costs two new trimmed right-hand sides, all of them trimmed and
evaluated as one batch. b(t_i) = (h, Mach) of e at the nodes is the production run's
discretisation error (up to second order in e and the quadrature); it replaces the
surrogate flown again at the reference tolerances (the same quantity up to the tight
run's own error), which cost 1.3x the mean trajectory; tested against that rerun and
against a run 1000x tighter (tests/test_integration_error.py).

It enters the error covariance as the rank-one term b b^T per variable: the measured
shape and size, fully correlated in time, zero-mean, so that the estimate stays the
error distribution of the trajectory the study delivers (the mean trajectory), not of a
better one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.core.aero import AeroProvider
from altraj.orchestrator.core.dynamics import TrimmedDynamics
from altraj.orchestrator.core.rk45 import DenseSolution

Array = NDArray[np.float64]

LOBATTO_POINTS = np.array([0.0, 0.5 - 0.5 / np.sqrt(5.0), 0.5 + 0.5 / np.sqrt(5.0), 1.0])
"""4-point Gauss-Lobatto abscissae on [0, 1] (exact to polynomial degree 5)."""
LOBATTO_WEIGHTS = np.array([1.0, 5.0, 5.0, 1.0]) / 12.0


def with_tolerance(config: StudyConfig, factor: float) -> StudyConfig:
    """The config with rtol and every atol multiplied by ``factor``."""
    data = config.model_dump(mode="json")
    data["integrator"]["rtol"] = config.integrator.rtol * factor
    data["integrator"]["atol"] = [a * factor for a in config.integrator.atol]
    return parse_config(data, "tolerance sweep")


def defect_error(
    dynamics: TrimmedDynamics,
    provider: AeroProvider,
    solution: DenseSolution,
    nodes: Array,
    A: Array,
    f_nodes: Array,
    delta_nodes: Array,
    P: Array,
    trim_step_deg: float,
) -> Array:
    """(N, 5) the global error x - u of the continuous ``solution`` u at ``nodes`` (N,)
    [s] (module docstring): A (N, 5, 5) and f_nodes (N, 5) the trimmed right-hand
    side's Jacobian and value at the nodes' states, delta_nodes (N,) [deg] the trimmed
    elevator there (the interior points' starting guesses), P (N-1, 5, 5) each interval's
    propagator of the variational equation. The interior Lobatto points are trimmed
    together (:meth:`ElevatorTrim.solve_rows`, difference step ``trim_step_deg``)
    and evaluated on ``provider`` in one call."""
    h = np.diff(nodes)
    sigma = LOBATTO_POINTS[1:-1]
    s = (nodes[:-1, None] + sigma * h[:, None]).ravel()  # (2(N-1),) interior points
    u = solution(s)
    z, rho = dynamics.aero_inputs_rows(s, u, np.interp(s, nodes, delta_nodes))
    dynamics.trim.solve_rows(s, z, trim_step_deg)
    f_inner = dynamics.rates_rows(u, z, provider.evaluate(z), rho)
    n_state = f_nodes.shape[1]
    d = np.empty((len(h), len(LOBATTO_POINTS), n_state))
    d[:, 0] = solution.derivative(nodes[:-1]) - f_nodes[:-1]
    d[:, -1] = solution.derivative(nodes[1:]) - f_nodes[1:]
    d[:, 1:-1] = (solution.derivative(s) - f_inner).reshape(len(h), 2, n_state)
    tau = (1.0 - LOBATTO_POINTS) * h[:, None]  # (N-1, 4) [s] from each point to t_i+1
    mid = 0.5 * (1.0 + LOBATTO_POINTS)[:, None, None]  # the middle of [s, t_i+1] / h
    A_mid = (1.0 - mid) * A[:-1, None] + mid * A[1:, None]  # (N-1, 4, 5, 5)
    once = np.einsum("kgab,kgb->kga", A_mid, d)
    twice = np.einsum("kgab,kgb->kga", A_mid, once)
    phi_d = d + tau[..., None] * once + 0.5 * tau[..., None] ** 2 * twice  # Phi(t_i+1, s) d
    forcing = h[:, None] * np.einsum("g,kga->ka", LOBATTO_WEIGHTS, phi_d)
    e = np.zeros((len(nodes), n_state))
    for i in range(len(h)):
        e[i + 1] = P[i] @ e[i] - forcing[i]
    return e


def rank_one_covariance(b: Array) -> Array:
    """(2, N, N) the covariance b_q b_q^T of each column q of ``b`` (N, 2)."""
    return np.einsum("iq,kq->qik", b, b)
