"""The first-order lag (with dead time) equivalent of a plant, fitted to its step response.

A model-based controller assumes a_des → a is the lag 1/(τs + 1), possibly after a dead time
θ (:attr:`~cacc_mpc.plants.base.PlantConfig.lag_s`). :func:`step_response` measures a plant
open loop (no ACC: the desired acceleration is imposed) for an a_des step around a cruise,
and :func:`identify_lag` fits

.. math::
    \\hat a_{k+1} = u_k + (\\hat a_k - u_k)\\,e^{-Δt/τ}, \\qquad u_k = a_{des}(t_k - θ)

(the exact discretisation of the lag under a zero-order hold; the delayed command is
interpolated linearly between samples, so θ need not be a multiple of Δt) to the measured
acceleration by least squares, min over (τ, θ) of Σ (â_k − a_k)² (Ljung 1999, *System
Identification*, ch. 7: prediction-error identification with an output-error model).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..constants import KMH_PER_MPS
from ..errors import ConfigError, check_nonnegative, check_positive
from .base import PlantConfig


class LagFit(NamedTuple):
    """The identified lag: τ [s], dead time θ [s] and the RMS output error [m/s²]."""

    lag_s: float
    dead_time_s: float
    rms_error_mps2: float


class StepResponse(NamedTuple):
    """One vehicle's open-loop response to an a_des step; row k is t_k (t = 0 at the step)."""

    time_s: np.ndarray
    accel_cmd_mps2: np.ndarray
    accel_mps2: np.ndarray
    speed_mps: np.ndarray
    signals: dict[str, np.ndarray]
    """The plant's recorded signals (``recorded_signals``: pedals, gear) over each step."""


def simulate_lag(
    time_s: np.ndarray,
    accel_cmd_mps2: np.ndarray,
    lag_s: float,
    dead_time_s: float = 0.0,
    initial_mps2: float | None = None,
) -> np.ndarray:
    """The response â of the lag τ after the dead time θ to the sampled command (each sample
    held over its step), from ``initial_mps2`` (default: the first command sample)."""
    t = np.asarray(time_s, dtype=float)
    u = np.interp(t - dead_time_s, t, np.asarray(accel_cmd_mps2, dtype=float))
    decay = np.exp(-np.diff(t) / lag_s)
    a = np.empty_like(t)
    a[0] = u[0] if initial_mps2 is None else initial_mps2
    for k in range(len(t) - 1):
        a[k + 1] = u[k] + (a[k] - u[k]) * decay[k]
    return a


def identify_lag(
    time_s: np.ndarray, accel_cmd_mps2: np.ndarray, accel_mps2: np.ndarray, *, fit_dead_time: bool = False
) -> LagFit:
    """Least-squares fit of τ (and θ with ``fit_dead_time``) of the lag a_des → a to a
    measured response (:func:`simulate_lag` is the model; the initial value is
    the measured one). Raises :class:`~cacc_mpc.ConfigError` for arrays of different lengths,
    fewer than 3 samples, time not increasing, or non-finite values."""
    t = np.asarray(time_s, dtype=float)
    u = np.asarray(accel_cmd_mps2, dtype=float)
    a = np.asarray(accel_mps2, dtype=float)
    if not (t.ndim == u.ndim == a.ndim == 1 and t.size == u.size == a.size and t.size >= 3):
        shapes = f"{t.shape}, {u.shape}, {a.shape}"
        raise ConfigError(f"identify_lag needs three 1-D arrays of one length >= 3, got shapes {shapes}")
    if not (np.isfinite(t).all() and np.isfinite(u).all() and np.isfinite(a).all()):
        raise ConfigError("identify_lag needs finite time_s, accel_cmd_mps2 and accel_mps2")
    if (np.diff(t) <= 0.0).any():
        raise ConfigError("identify_lag needs increasing time_s")
    step = float(np.median(np.diff(t)))
    span = float(t[-1] - t[0])

    def residual(p: np.ndarray) -> np.ndarray:
        return simulate_lag(t, u, p[0], p[1] if fit_dead_time else 0.0, initial_mps2=a[0]) - a

    x0 = [max(0.1 * span, 2.0 * step), 0.5 * step] if fit_dead_time else [max(0.1 * span, 2.0 * step)]
    lower = [0.2 * step, 0.0] if fit_dead_time else [0.2 * step]
    upper = [10.0 * span, 0.5 * span] if fit_dead_time else [10.0 * span]
    from scipy.optimize import least_squares  # imported where a lag is fitted

    fit = least_squares(residual, x0, bounds=(lower, upper), x_scale=[0.1] * len(x0))
    rms = float(np.sqrt(np.mean(fit.fun**2)))
    return LagFit(float(fit.x[0]), float(fit.x[1]) if fit_dead_time else 0.0, rms)


def step_response(
    plant_config: PlantConfig,
    speed_mps: float = 80.0 / KMH_PER_MPS,
    step_mps2: float = 1.0,
    duration_s: float = 5.0,
    step_s: float = 0.01,
    *,
    settle_s: float = 1.0,
    mu: float = 0.8,
) -> StepResponse:
    """Simulate one vehicle of ``plant_config`` open loop (no ACC): steady cruise at
    ``speed_mps`` with a_des = 0 for ``settle_s``, then a_des = ``step_mps2`` for
    ``duration_s``. Time is 0 at the step (the settling samples have t < 0)."""
    check_nonnegative("speed_mps", speed_mps)
    check_positive("duration_s", duration_s)
    check_positive("step_s", step_s)
    check_nonnegative("settle_s", settle_s)
    n_settle = round(settle_s / step_s)
    n = n_settle + round(duration_s / step_s)
    bank = type(plant_config).build_bank([plant_config], step_s, np.array([float(speed_mps)]), np.zeros(1))
    x, v, a = np.zeros(1), np.array([float(speed_mps)]), np.zeros(1)
    cmd = np.zeros(n + 1)
    cmd[n_settle:] = float(step_mps2)
    accel, speed = np.empty(n + 1), np.empty(n + 1)
    signals = {name: np.full(n + 1, np.nan) for name in plant_config.recorded_signals}
    mu_arr = np.array([float(mu)])
    accel[0], speed[0] = a[0], v[0]
    for k in range(n):
        values = bank.step(x, v, a, cmd[k : k + 1], mu_arr)
        for name, value in zip(plant_config.recorded_signals, values, strict=True):
            signals[name][k] = value[0]
        accel[k + 1], speed[k + 1] = a[0], v[0]
    time = (np.arange(n + 1) - n_settle) * step_s
    return StepResponse(time, cmd, accel, speed, signals)
