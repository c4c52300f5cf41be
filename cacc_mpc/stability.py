r"""Frequency-domain string stability of the linear spacing laws.

For a string of identical vehicles, each with a first-order lower level

.. math::
    \dot a = \frac{a_{des} - a}{\tau}
    \quad\Longleftrightarrow\quad
    X(s) = \frac{A_{des}(s)}{s^2(\tau s + 1)}

(τ = ``lag_s``), the *string transfer function* Γ(s) maps the predecessor's acceleration
to the follower's. Because the vehicles are identical, the same Γ maps speed to speed and
position to position (X_i = G A_{des,i} with one G for all). The string is (L2-)string
stable when

.. math::
    \|\Gamma\|_\infty = \sup_{\omega \ge 0} |\Gamma(j\omega)| \le 1 .

All the laws below have Γ(0) = 1 (a constant speed is reproduced exactly), so the peak is
always ≥ 1; "string stable" here means ``peak ≤ 1 + PEAK_TOLERANCE``.

A V2V communication delay θ = ``delay_s`` enters as the exact factor exp(−jωθ) on the
communicated term (no Padé approximation: the frequency response of a pure delay is known
in closed form, so an approximation would only add error). Γ is therefore held as

.. math::
    \Gamma(s) = \Gamma_{direct}(s) + \Gamma_{delayed}(s)\, e^{-\theta s}

with two rational python-control transfer functions (see :class:`StringTransferFunction`).

Laws (``controller`` is a registered name or a config object; each config provides its own
Γ through ``ControllerConfig.string_transfer_function``, built from the functions below):

- ``"ctg"``: Ioannou & Chien constant-time-gap law (paper eq. ``controller_CTH``).
  Radar only, so θ does not enter.
- ``"acc"``: the commercial ACC's spacing law (Winner, paper eq. ``eq_winner``) with
  τ_v = h and τ_d = γ/h (eq. ``taudgamma``). Radar only, so θ does not enter. The other ACC
  modes (speed control, transitional manoeuvres) are not linear following laws and are not
  part of Γ.
- ``"cacc"``: the CACC with Add-Ons keeps the same Winner spacing law; its Add-Ons (Ṙ_mod,
  braking distance, h_mod, μ-limits) are nonlinear and are **ignored** here, so Γ is that of
  the Winner law at the CACC's time gap.
- ``"ploeg"``: Ploeg et al. 2011 CACC with feed-forward of the predecessor's desired
  acceleration over V2V, delayed by θ.

- ``"mpc"``: the MPC without active constraints is a linear sampled law; its Γ is the
  exact sampled-data response of :class:`cacc_mpc.controllers.mpc.linear.SampledStringResponse`
  (with the configured extrapolation of the delayed broadcast acceleration; a broadcast
  plan is not part of it), evaluated up to the Nyquist frequency π/T_s.

If the rational part of Γ has a pole with Re ≥ 0 (one vehicle's loop is unstable), the
H∞ norm is infinite and :func:`peak_string_gain` returns ``math.inf``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from .controllers.base import ControllerConfig, controller_config
from .errors import ConfigError, check_finite, check_nonnegative, check_positive

__all__ = [
    "DEFAULT_TIME_GAP_BOUNDS_S",
    "PEAK_TOLERANCE",
    "StringTransferFunction",
    "ctg_string_transfer_function",
    "frequency_response",
    "min_stable_time_gap",
    "peak_gain_of",
    "peak_string_gain",
    "ploeg_string_transfer_function",
    "string_transfer_function",
    "winner_law_string_transfer_function",
    "winner_string_transfer_function",
]

PEAK_TOLERANCE = 1e-6
"""A peak |Γ| ≤ 1 + PEAK_TOLERANCE counts as string stable (absorbs round-off at the
exactly-marginal points, e.g. CTG at h = 2τ where |Γ| touches 1 at ω > 0)."""

DEFAULT_TIME_GAP_BOUNDS_S = (0.01, 10.0)
"""Search range [s] of :func:`min_stable_time_gap`: from a gap far below any practical
CACC (0.01 s) to far above any ACC setting (10 s)."""

_OMEGA_GRID_RPS = np.logspace(-3.0, 2.0, 2001)
"""Dense log grid [rad/s] for the peak search: 400 points per decade, i.e. a spacing of
0.6 % — fine enough to resolve the exp(−jωθ) ripples (period 2π/θ ≥ 31 rad/s for
θ ≤ 0.2 s) up to 100 rad/s, well above the lower-level bandwidth 1/τ."""

_POLE_MARGIN = 1e-9
"""Poles with real part ≥ −_POLE_MARGIN [1/s] count as unstable."""

_TIME_GAP_SCAN_POINTS = 25
"""Coarse log scan of the time-gap range before the bisection (see min_stable_time_gap)."""

_TIME_GAP_XTOL_S = 1e-6
"""Bisection stops when the bracket on h is narrower than this [s]."""


@dataclass(frozen=True)
class StringTransferFunction:
    r"""Γ(s) = direct(s) + delayed(s)·exp(−θ s), θ = ``delay_s``.

    Attributes
    ----------
    direct:
        Rational part acting on undelayed signals (radar, own states).
    delayed:
        Rational part multiplying exp(−θ s) (V2V feed-forward); the zero transfer function
        for radar-only laws.
    delay_s:
        Communication delay θ [s] (0 for radar-only laws, whatever delay was asked).
    controller_name:
        Registered name of the law (``"ctg"``, ``"acc"``, ``"cacc"``, ``"ploeg"``).
    """

    direct: control.TransferFunction
    delayed: control.TransferFunction
    delay_s: float
    controller_name: str

    def frequency_response(self, omega_rps: ArrayLike) -> NDArray[np.complex128]:
        """Complex Γ(jω) at the angular frequencies ``omega_rps`` [rad/s] (same shape)."""
        omega = np.asarray(omega_rps, dtype=float)
        if not np.all(np.isfinite(omega)):
            raise ConfigError(f"omega_rps must be finite, got {omega_rps!r}")
        flat = omega.reshape(-1)
        s = 1j * flat
        direct = np.asarray(self.direct(s), dtype=complex).reshape(-1)
        delayed = np.asarray(self.delayed(s), dtype=complex).reshape(-1)
        response = direct + delayed * np.exp(-1j * flat * self.delay_s)
        return response.reshape(omega.shape)

    def magnitude(self, omega_rps: ArrayLike) -> NDArray[np.float64]:
        """|Γ(jω)| [–] at ``omega_rps`` [rad/s], for Bode magnitude plots."""
        return np.abs(self.frequency_response(omega_rps))

    def dc_gain(self) -> float:
        """Γ(0) (the delay factor is 1 at ω = 0); 1 for every law of this module."""
        return float(np.real(self.frequency_response(0.0)))

    def poles(self) -> NDArray[np.complex128]:
        """Poles [1/s] of the rational parts (the delay adds none)."""
        return np.concatenate([np.atleast_1d(self.direct.poles()), np.atleast_1d(self.delayed.poles())])

    def is_internally_stable(self) -> bool:
        """True if every pole of the rational parts has Re < 0."""
        poles = self.poles()
        return bool(poles.size == 0 or np.max(poles.real) < -_POLE_MARGIN)

    def peak_gain(self) -> float:
        """sup over ω ≥ 0 of |Γ(jω)| [–]; ``math.inf`` if not internally stable (see :func:`peak_gain_of`)."""
        return peak_gain_of(self)


def peak_gain_of(response: Any, omega_max_rps: float = float(_OMEGA_GRID_RPS[-1])) -> float:
    """sup over 0 ≤ ω ≤ ``omega_max_rps`` of |Γ(jω)| of any ``response`` with
    ``frequency_response``, ``dc_gain`` and ``is_internally_stable``; ``math.inf`` if it is not
    internally stable.

    The supremum is the largest of |Γ(0)|, the maximum on a dense log grid (1e-3 … 1e2 rad/s,
    2001 points, cut at ``omega_max_rps``, e.g. the Nyquist frequency of a sampled law) and a
    bounded scalar maximisation (Brent) between the two grid neighbours of the grid maximum.
    When the grid maximum is at the first grid point the supremum is approached as ω → 0,
    where Γ(0) is evaluated exactly.
    """
    if not response.is_internally_stable():
        return math.inf
    grid = _OMEGA_GRID_RPS[_OMEGA_GRID_RPS <= omega_max_rps]
    mags = np.abs(response.frequency_response(grid))
    i = int(np.argmax(mags))
    peak = max(abs(response.dc_gain()), float(mags[i]))
    lo = grid[max(i - 1, 0)]
    hi = grid[min(i + 1, grid.size - 1)]
    res = minimize_scalar(
        lambda w: -float(np.abs(response.frequency_response(w))),
        bounds=(float(lo), float(hi)),
        method="bounded",
        options={"xatol": 1e-10 * float(hi)},
    )
    return max(peak, -float(res.fun))


def winner_string_transfer_function(
    time_gap_s: float, tau_v_s: float, tau_d_s: float, lag_s: float
) -> control.TransferFunction:
    r"""Γ(s) of the Winner spacing law (paper eq. ``eq_winner``) with free τ_v and τ_d.

    Law: a_des = Ṙ/τ_v − (d_set − R)/(τ_v τ_d), d_set = d_min + h v (eq. ``eq_CTH_FCA``).
    Linearised about steady following (d_min drops out), with R = x_{i−1} − x_i − L,
    Ṙ = s(X_{i−1} − X_i) and τ_v τ_d s²(τ s + 1) X_i = τ_d·(τ_v A_des,i):

    .. math::
        \tau_v\tau_d s^2(\tau s+1) X_i = (\tau_d s + 1) X_{i-1} - (\tau_d s + h s + 1) X_i

    .. math::
        \Gamma(s) = \frac{\tau_d s + 1}
                         {\tau_v\tau_d\tau s^3 + \tau_v\tau_d s^2 + (\tau_d + h) s + 1}

    Without lag (τ → 0) |Γ(jω)| ≤ 1 for all ω iff τ_v ≤ h(1 + h/(2τ_d)), the paper's
    eq. ``tau_string_stab`` (Winner handbook); that is the low-frequency condition and stays
    necessary with a lag, but with τ > 0 it is no longer sufficient. With τ_v = h and
    τ_d = γ/h (eq. ``taudgamma``) Γ equals the CTG law's with λ = h/γ, so the exact condition
    becomes h ≥ 2τ.

    Parameters
    ----------
    time_gap_s: h [s]. tau_v_s: τ_v [s]. tau_d_s: τ_d [s]. lag_s: lower-level lag τ [s].
    """
    h = check_positive("time_gap_s", time_gap_s)
    tv = check_positive("tau_v_s", tau_v_s)
    td = check_positive("tau_d_s", tau_d_s)
    tau = check_positive("lag_s", lag_s)
    return control.tf([td, 1.0], [tv * td * tau, tv * td, td + h, 1.0])


def _ctg_tf(time_gap_s: float, gain_lambda_1ps: float, lag_s: float) -> control.TransferFunction:
    """Γ(s) = (s + λ)/(hτ s³ + h s² + (1 + λh) s + λ) of the CTG law (see string_transfer_function)."""
    h, lam, tau = time_gap_s, gain_lambda_1ps, lag_s
    return control.tf([1.0, lam], [h * tau, h, 1.0 + lam * h, lam])


def _ploeg_parts(
    time_gap_s: float, kp: float, kd: float, lag_s: float
) -> tuple[control.TransferFunction, control.TransferFunction]:
    """(direct, delayed) parts of the Ploeg Γ(s) (see string_transfer_function)."""
    h, tau = time_gap_s, lag_s
    plant_den = [tau, 1.0, 0.0, 0.0]  # s²(τ s + 1)
    loop = np.polyadd(plant_den, [kd, kp])  # s²(τ s + 1) + k_d s + k_p
    den = np.polymul([h, 1.0], loop)
    return control.tf([kd, kp], den), control.tf(plant_den, den)


def _resolve(controller: str | ControllerConfig) -> ControllerConfig:
    return controller_config(controller)


def _field(config: ControllerConfig, field: str) -> float:
    """A positive numeric field of ``config``, read by name (ConfigError if absent or bad)."""
    owner = type(config).__name__
    if not hasattr(config, field):
        raise ConfigError(f"{owner} (controller {config.name!r}) has no field {field!r}")
    return check_positive(f"{owner}.{field}", getattr(config, field))


def _zero_tf() -> control.TransferFunction:
    return control.tf([0.0], [1.0])


def string_transfer_function(
    controller: str | ControllerConfig, lag_s: float, delay_s: float
) -> StringTransferFunction:
    r"""Γ(s) from the predecessor's acceleration to the follower's, identical vehicles.

    Parameters
    ----------
    controller:
        A registered name or a config object. The config provides its own Γ
        (``ControllerConfig.string_transfer_function``); the laws below and the MPC
        (:class:`cacc_mpc.controllers.mpc.linear.SampledStringResponse`) do, others raise
        :class:`ConfigError`.
    lag_s:
        Lower-level lag τ [s], > 0 (ȧ = (a_des − a)/τ).
    delay_s:
        V2V delay θ [s], ≥ 0. Ignored (Γ has no delay) for the radar-only laws ``"ctg"``,
        ``"acc"`` and ``"cacc"``: a radar-only law has no communication delay.

    Derivations (linearised about steady following, R = x_{i−1} − x_i − L, Ṙ = v_{i−1} −
    v_i, d_min drops out; X_i = A_des,i / (s²(τs + 1))):

    **CTG** (Ioannou & Chien 1993; Rajamani 2012 §7; paper eq. ``controller_CTH``),
    a_des = (Ṙ − λ(d_min + h v − R))/h with λ = ``gain_lambda_1ps``:

    .. math::
        h s^2(\tau s+1) X_i = (s+\lambda) X_{i-1} - (s + \lambda h s + \lambda) X_i
        \;\Rightarrow\;
        \Gamma(s) = \frac{s+\lambda}{h\tau s^3 + h s^2 + (1+\lambda h) s + \lambda}

    |den|² − |num|² = ω²[λ²h² + (h² − 2hτ(1+λh))ω² + h²τ²ω⁴] ≥ 0 for all ω iff h ≥ 2τ
    (paper eq. ``condition_CTH``); at h = 2τ the peak is exactly 1, reached at ω > 0.

    **Winner** (``"acc"``, ``"cacc"``; paper eq. ``eq_winner``), τ_v = h, τ_d = γ/h with
    γ = ``spacing_tau_product_s2`` (eq. ``taudgamma``): see
    :func:`winner_string_transfer_function`; with τ_v τ_d = γ,

    .. math::
        \Gamma(s) = \frac{(\gamma/h) s + 1}{\gamma\tau s^3 + \gamma s^2 + (\gamma/h + h) s + 1}
                  = \frac{s + h/\gamma}{h\tau s^3 + h s^2 + (1 + h^2/\gamma) s + h/\gamma},

    i.e. the CTG Γ with λ = h/γ. For ``"cacc"`` the nonlinear Add-Ons are ignored.

    **Ploeg** (Ploeg et al., "Design and experimental evaluation of cooperative adaptive
    cruise control", IEEE ITSC 2011), h u̇ = −u + k_p e + k_d ė + u_{i−1}(t − θ),
    e = R − r − h v, a = u/(τs + 1), k_p = ``gain_kp_1ps2``, k_d = ``gain_kd_1ps``. With
    E = X_{i−1} − (1 + hs) X_i, K = k_p + k_d s, G = 1/(s²(τs+1)) and X = G U for both cars:

    .. math::
        (hs+1)(1 + K G)\, U_i = (K G + e^{-\theta s})\, U_{i-1}
        \;\Rightarrow\;
        \Gamma(s) = \frac{k_p + k_d s + e^{-\theta s} s^2(\tau s+1)}
                         {(hs+1)\,(s^2(\tau s+1) + k_d s + k_p)}

    At θ = 0 this reduces to 1/(hs + 1): string stable for every h > 0.
    """
    config = _resolve(controller)
    tau = check_positive("lag_s", lag_s)
    theta = check_nonnegative("delay_s", delay_s)
    check_positive(f"{type(config).__name__}.time_gap_s", config.time_gap_s)
    return config.string_transfer_function(tau, theta)


def ctg_string_transfer_function(config: ControllerConfig, lag_s: float) -> StringTransferFunction:
    """Γ of the CTG law of ``config`` (``gain_lambda_1ps``); see :func:`string_transfer_function`."""
    direct = _ctg_tf(config.time_gap_s, _field(config, "gain_lambda_1ps"), lag_s)
    return StringTransferFunction(direct, _zero_tf(), 0.0, config.name)


def winner_law_string_transfer_function(config: ControllerConfig, lag_s: float) -> StringTransferFunction:
    """Γ of the Winner spacing law with τ_v = h, τ_d = γ/h (``spacing_tau_product_s2``)."""
    h = config.time_gap_s
    gamma = _field(config, "spacing_tau_product_s2")
    return StringTransferFunction(winner_string_transfer_function(h, h, gamma / h, lag_s), _zero_tf(), 0.0, config.name)


def ploeg_string_transfer_function(config: ControllerConfig, lag_s: float, delay_s: float) -> StringTransferFunction:
    """Γ of the Ploeg law of ``config`` (``gain_kp_1ps2``, ``gain_kd_1ps``) with V2V delay θ."""
    kp, kd = _field(config, "gain_kp_1ps2"), _field(config, "gain_kd_1ps")
    direct, delayed = _ploeg_parts(config.time_gap_s, kp, kd, lag_s)
    return StringTransferFunction(direct, delayed, delay_s, config.name)


def frequency_response(
    controller: str | ControllerConfig, lag_s: float, delay_s: float, omega_rps: ArrayLike
) -> NDArray[np.complex128]:
    """Complex Γ(jω) at ``omega_rps`` [rad/s] (same shape); see :func:`string_transfer_function`.

    ``np.abs`` of the result is the Bode magnitude [–] (20·log10 for dB).
    """
    return string_transfer_function(controller, lag_s, delay_s).frequency_response(omega_rps)


def peak_string_gain(controller: str | ControllerConfig, lag_s: float, delay_s: float) -> float:
    """sup over ω ≥ 0 of |Γ(jω)| [–] for lag τ = ``lag_s`` [s] and V2V delay θ = ``delay_s`` [s].

    ≥ 1 always (Γ(0) = 1); ≤ 1 + :data:`PEAK_TOLERANCE` means string stable. ``math.inf`` if
    the vehicle loop itself is unstable. See :meth:`StringTransferFunction.peak_gain` for the
    numerical method and :func:`string_transfer_function` for Γ and its arguments.
    """
    return string_transfer_function(controller, lag_s, delay_s).peak_gain()


def min_stable_time_gap(
    controller: str | ControllerConfig,
    lag_s: float,
    delay_s: float,
    *,
    time_gap_bounds_s: tuple[float, float] = DEFAULT_TIME_GAP_BOUNDS_S,
) -> float:
    """Smallest time gap h [s] with peak |Γ| ≤ 1 + :data:`PEAK_TOLERANCE`.

    Only the config's ``time_gap_s`` is varied; all its other fields are kept (for ``"acc"``
    and ``"cacc"`` τ_v = h and τ_d = γ/h follow h, as in the paper's eq. ``taudgamma``).

    Search range ``time_gap_bounds_s`` = (h_lo, h_hi), default (0.01, 10) s:

    - not string stable at h_hi → ``math.inf``;
    - string stable at h_lo → h_lo (e.g. Ploeg at θ = 0, stable for every h > 0);
    - otherwise the range is scanned on 25 log-spaced gaps, the largest unstable scan point
      and its stable neighbour bracket the boundary, and bisection narrows it to 1e-6 s;
      the upper end of the bracket is returned, so the result is (just) stable. The result
      is thus the smallest h above which every scanned gap is stable.

    Parameters as in :func:`string_transfer_function`.
    """
    config = _resolve(controller)
    check_positive("lag_s", lag_s)
    check_nonnegative("delay_s", delay_s)
    h_lo, h_hi = _check_bounds(time_gap_bounds_s)

    def stable(h: float) -> bool:
        trial = config.replace(time_gap_s=h)
        return string_transfer_function(trial, lag_s, delay_s).peak_gain() <= 1.0 + PEAK_TOLERANCE

    if not stable(h_hi):
        return math.inf
    if stable(h_lo):
        return h_lo
    scan = np.geomspace(h_lo, h_hi, _TIME_GAP_SCAN_POINTS)
    unstable_below, stable_above = h_lo, h_hi
    for k in range(scan.size - 2, 0, -1):  # from the top, skipping the ends already tested
        if not stable(float(scan[k])):
            unstable_below, stable_above = float(scan[k]), float(scan[k + 1])
            break
        stable_above = float(scan[k])
    while stable_above - unstable_below > _TIME_GAP_XTOL_S:
        mid = 0.5 * (unstable_below + stable_above)
        if stable(mid):
            stable_above = mid
        else:
            unstable_below = mid
    return stable_above


def _check_bounds(bounds: Any) -> tuple[float, float]:
    try:
        lo_raw, hi_raw = bounds
    except (TypeError, ValueError):
        raise ConfigError(f"time_gap_bounds_s must be a pair (low, high) in s, got {bounds!r}") from None
    lo = check_positive("time_gap_bounds_s[0]", lo_raw)
    hi = check_finite("time_gap_bounds_s[1]", hi_raw)
    if hi <= lo:
        raise ConfigError(f"time_gap_bounds_s must have low < high, got {bounds!r}")
    return lo, hi
