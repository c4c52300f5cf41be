r"""Transfer-function algebra of the linear spacing laws: the string transfer function Γ.

For a string of identical vehicles, each with a first-order lower level

.. math::
    \dot a = \frac{a_{des} - a}{\tau}
    \quad\Longleftrightarrow\quad
    X(s) = \frac{A_{des}(s)}{s^2(\tau s + 1)}

(τ = ``lag_s``), Γ(s) maps the predecessor's acceleration to the follower's (with one G for
all vehicles the same Γ maps speed to speed and position to position).

A V2V communication delay θ = ``delay_s`` enters as the exact factor exp(−jωθ) on the
communicated term (the frequency response of a pure delay is known in closed form, so a Padé
approximation would only add error). Γ is therefore held as

.. math::
    \Gamma(s) = \Gamma_{direct}(s) + \Gamma_{delayed}(s)\, e^{-\theta s}

with two rational python-control transfer functions (:class:`StringTransferFunction`).

This module is the algebra the laws use to state their own Γ
(``ControllerConfig.string_transfer_function``); it reads a config only through its field
names, so it sits below the controllers. The analysis built on it (string stability of a
registered law, the smallest stable time gap) is :mod:`cacc_mpc.stability`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigError, check_positive

if TYPE_CHECKING:
    import control  # python-control (0.6 s of import, matplotlib with it): imported where a Γ is built

__all__ = [
    "FrequencyResponse",
    "LawConfig",
    "StringTransferFunction",
    "ctg_string_transfer_function",
    "peak_gain_of",
    "ploeg_string_transfer_function",
    "winner_law_string_transfer_function",
    "winner_string_transfer_function",
]

_OMEGA_GRID_RPS = np.logspace(-3.0, 2.0, 2001)
"""Dense log grid [rad/s] for the peak search: 400 points per decade, i.e. a spacing of
0.6 % — fine enough to resolve the exp(−jωθ) ripples (period 2π/θ ≥ 31 rad/s for
θ ≤ 0.2 s) up to 100 rad/s, well above the lower-level bandwidth 1/τ."""

_POLE_MARGIN = 1e-9
"""Poles with real part ≥ −_POLE_MARGIN [1/s] count as unstable."""


class LawConfig(Protocol):
    """What the Γ builders read of a controller config: its registered name and time gap h [s]
    (the gains are read by field name, see :func:`ctg_string_transfer_function`)."""

    @property
    def name(self) -> str: ...

    @property
    def time_gap_s(self) -> float: ...


class FrequencyResponse(Protocol):
    """What :func:`peak_gain_of` and the stability analysis read of a law's Γ: the
    :class:`StringTransferFunction` of a continuous law, or a sampled law's own response (the
    MPC's :class:`~cacc_mpc.controllers.mpc.linear.SampledStringResponse`)."""

    @property
    def controller_name(self) -> str: ...

    def frequency_response(self, omega_rps: np.ndarray | float) -> np.ndarray: ...

    def dc_gain(self) -> float: ...

    def is_internally_stable(self) -> bool: ...

    def peak_gain(self) -> float: ...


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


def peak_gain_of(response: FrequencyResponse, omega_max_rps: float = float(_OMEGA_GRID_RPS[-1])) -> float:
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
    from scipy.optimize import minimize_scalar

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
    return _tf([td, 1.0], [tv * td * tau, tv * td, td + h, 1.0])


def _ctg_tf(time_gap_s: float, gain_lambda_1ps: float, lag_s: float) -> control.TransferFunction:
    """Γ(s) = (s + λ)/(hτ s³ + h s² + (1 + λh) s + λ) of the CTG law (derivation in
    :func:`cacc_mpc.stability.string_transfer_function`)."""
    h, lam, tau = time_gap_s, gain_lambda_1ps, lag_s
    return _tf([1.0, lam], [h * tau, h, 1.0 + lam * h, lam])


def _ploeg_parts(
    time_gap_s: float, kp: float, kd: float, lag_s: float
) -> tuple[control.TransferFunction, control.TransferFunction]:
    """(direct, delayed) parts of the Ploeg Γ(s) (derivation in
    :func:`cacc_mpc.stability.string_transfer_function`)."""
    h, tau = time_gap_s, lag_s
    plant_den = [tau, 1.0, 0.0, 0.0]  # s²(τ s + 1)
    loop = np.polyadd(plant_den, [kd, kp])  # s²(τ s + 1) + k_d s + k_p
    den = np.polymul([h, 1.0], loop)
    return _tf([kd, kp], den), _tf(plant_den, den)


def _field(config: LawConfig, field: str) -> float:
    """A positive numeric field of ``config``, read by name (ConfigError if absent or bad)."""
    owner = type(config).__name__
    if not hasattr(config, field):
        raise ConfigError(f"{owner} (controller {config.name!r}) has no field {field!r}")
    return check_positive(f"{owner}.{field}", getattr(config, field))


def _zero_tf() -> control.TransferFunction:
    return _tf([0.0], [1.0])


def _tf(num: ArrayLike, den: ArrayLike) -> control.TransferFunction:
    """The rational transfer function num(s)/den(s) (coefficients highest power first), by
    python-control, imported here: its import (with matplotlib) is most of what
    ``import cacc_mpc`` would otherwise cost, and only the frequency-domain analysis needs it."""
    import control

    return control.tf(num, den)


def ctg_string_transfer_function(config: LawConfig, lag_s: float) -> StringTransferFunction:
    """Γ of the CTG law of ``config`` (``gain_lambda_1ps``); see
    :func:`cacc_mpc.stability.string_transfer_function`."""
    direct = _ctg_tf(config.time_gap_s, _field(config, "gain_lambda_1ps"), lag_s)
    return StringTransferFunction(direct, _zero_tf(), 0.0, config.name)


def winner_law_string_transfer_function(config: LawConfig, lag_s: float) -> StringTransferFunction:
    """Γ of the Winner spacing law with τ_v = h, τ_d = γ/h (``spacing_tau_product_s2``)."""
    h = config.time_gap_s
    gamma = _field(config, "spacing_tau_product_s2")
    return StringTransferFunction(winner_string_transfer_function(h, h, gamma / h, lag_s), _zero_tf(), 0.0, config.name)


def ploeg_string_transfer_function(config: LawConfig, lag_s: float, delay_s: float) -> StringTransferFunction:
    """Γ of the Ploeg law of ``config`` (``gain_kp_1ps2``, ``gain_kd_1ps``) with V2V delay θ."""
    kp, kd = _field(config, "gain_kp_1ps2"), _field(config, "gain_kd_1ps")
    direct, delayed = _ploeg_parts(config.time_gap_s, kp, kd, lag_s)
    return StringTransferFunction(direct, delayed, delay_s, config.name)
