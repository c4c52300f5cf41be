"""The MPC's prediction model: the spacing dynamics, their exact discretisation, the
condensed predictions over the horizon and the stopping distance the braking rows bound.

**Model** (constant-time-gap spacing, first-order lower level), state
x = [e, Δv, v, a]ᵀ, input u = a_des, disturbance d = a_p (the predecessor's acceleration):

.. math::
    \\dot e = \\Delta v - h\\,a, \\qquad \\dot{\\Delta v} = a_p - a, \\qquad
    \\dot v = a, \\qquad \\dot a = \\frac{u - a}{\\tau}

e = R − (d_min + h v) is the spacing error, Δv = v_p − v the relative speed (radar Ṙ),
τ the model's lag (``MPCConfig.model_lag_s``, by default the plant's nominal lag from
``ControllerContext.lag_s``). u and d are held over each sample period T_s (zero-order
hold); the discretisation x_{k+1} = A x_k + B u_k + E d_k is exact (matrix exponential of
the augmented system). Over the horizon N the predictions are affine in the inputs
U = (u_0 … u_{N−1}) (condensed form): X = Φ x_0 + Γ U + Ψ D.

The quadratic program on this model (cost, constraints, the per-step update and the
unconstrained check, built once per run) is :mod:`.condensed`; its names (:class:`CondensedQP`,
:class:`StepData`, :class:`Weights`, :class:`QPOutcome`, …).
"""

from __future__ import annotations

import math

import numpy as np

N_STATES = 4
E_, DV_, V_, A_ = range(N_STATES)
"""Indices of e, Δv, v, a in the state."""


def continuous_model(time_gap_s: float, lag_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_c, B_c, E_c) of the model in the module docstring."""
    a = np.zeros((N_STATES, N_STATES))
    a[E_, DV_], a[E_, A_] = 1.0, -time_gap_s
    a[DV_, A_] = -1.0
    a[V_, A_] = 1.0
    a[A_, A_] = -1.0 / lag_s
    b = np.zeros(N_STATES)
    b[A_] = 1.0 / lag_s
    e = np.zeros(N_STATES)
    e[DV_] = 1.0
    return a, b, e


def discrete_model(time_gap_s: float, lag_s: float, step_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (A, B, E) over ``step_s``."""
    ac, bc, ec = continuous_model(time_gap_s, lag_s)
    aug = np.zeros((N_STATES + 2, N_STATES + 2))
    aug[:N_STATES, :N_STATES] = ac
    aug[:N_STATES, N_STATES] = bc
    aug[:N_STATES, N_STATES + 1] = ec
    import scipy.linalg  # imported where used: 0.4 s of import that `import cacc_mpc` need not pay

    m = scipy.linalg.expm(aug * step_s)
    return m[:N_STATES, :N_STATES], m[:N_STATES, N_STATES], m[:N_STATES, N_STATES + 1]


def prediction_matrices(
    a: np.ndarray, b: np.ndarray, e: np.ndarray, horizon: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, Γ, Ψ) with the stacked states X = (x_1 … x_N) = Φ x_0 + Γ U + Ψ D."""
    n = N_STATES
    phi = np.zeros((horizon * n, n))
    impulses_b = np.zeros((horizon, n))  # A^k B
    impulses_e = np.zeros((horizon, n))  # A^k E
    power = np.eye(n)
    for k in range(horizon):
        impulses_b[k], impulses_e[k] = power @ b, power @ e
        power = a @ power
        phi[k * n : (k + 1) * n] = power  # A^{k+1}
    # block Toeplitz: rows of x_{k+1}, column j holds A^{k−j} B for j ≤ k
    lag = np.arange(horizon)[:, None] - np.arange(horizon)[None, :]
    causal = lag >= 0
    gamma = np.where(causal[:, None, :], impulses_b[np.clip(lag, 0, None)].transpose(0, 2, 1), 0.0)
    psi = np.where(causal[:, None, :], impulses_e[np.clip(lag, 0, None)].transpose(0, 2, 1), 0.0)
    return phi, gamma.reshape(horizon * n, horizon), psi.reshape(horizon * n, horizon)


def stopping_distance_m(
    speed_mps: np.ndarray | float,
    accel_mps2: np.ndarray | float,
    dead_time_s: float,
    lag_s: float,
    decel_mps2: float,
) -> np.ndarray | float:
    """An upper bound of the distance [m] a lagged car needs to stop: from speed v and
    acceleration a it keeps a for the dead time t_d, then commands −b through its first-order
    lag τ.

    After the dead time (v₁ = v + a t_d) the speed is v₁ − b t + (a + b) τ (1 − e^{−t/τ})
    ≤ w + b τ − b t with w = v₁ + a τ = v + (t_d + τ) a (for a ≥ −b), so

    D = t_d v + ½ a t_d² + τ w + w²/(2b) + ½ b τ²

    (the area under that line until it reaches 0; a stop with no lag and no dead time gives
    v²/(2b)). The last term is what the line overstates in the first τ.
    """
    w = speed_mps + (dead_time_s + lag_s) * accel_mps2
    return (
        dead_time_s * speed_mps
        + 0.5 * accel_mps2 * dead_time_s**2
        + lag_s * w
        + w * w / (2.0 * decel_mps2)
        + 0.5 * decel_mps2 * lag_s**2
    )


def sight_speed_mps(
    sight_m: float, dead_time_s: float, lag_s: float, decel_mps2: float, standstill_gap_m: float
) -> float:
    """The highest speed [m/s] from which a car at constant speed stops d_min short of an
    obstacle first seen ``sight_m`` ahead (the radar's range): the root v ≥ 0 of
    :func:`stopping_distance_m` (a = 0) + d_min = sight,

        v = b (√((t_d + τ)² + 2 (sight − d_min − ½ b τ²)/b) − (t_d + τ)),

    0 where even a standing car is too close; inf for an unlimited sight."""
    if not math.isfinite(sight_m):
        return math.inf
    reach = dead_time_s + lag_s
    room = sight_m - standstill_gap_m - 0.5 * decel_mps2 * lag_s**2
    if room <= 0.0:
        return 0.0
    return decel_mps2 * (math.sqrt(reach * reach + 2.0 * room / decel_mps2) - reach)
