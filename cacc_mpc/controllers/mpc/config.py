"""Settings of the model predictive controller (registered as ``"mpc"``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from ...errors import ConfigError, check_bool, check_finite, check_int, check_nonnegative, check_positive
from ..base import ControllerConfig, ControllerContext, register
from ..prediction import EXTRAPOLATIONS
from .model import CondensedQP, Weights

if TYPE_CHECKING:
    from collections.abc import Callable
    from typing import Any

    from ...freqresp import FrequencyResponse
    from ..base import Controller

BACKENDS = ("native", "casadi")

_IMPLEMENTATION: dict[str, Callable[..., Any]] = {}
"""What :meth:`MPCConfig.build` and :meth:`MPCConfig.string_transfer_function` construct:
``"controller"`` (:class:`~cacc_mpc.controllers.mpc.controller.MPCController`) and
``"string_response"`` (:class:`~cacc_mpc.controllers.mpc.linear.SampledStringResponse`).
Both read the config, so they sit above this module and are handed in by
:func:`implement_with` from the package ``__init__`` right after it has imported them. Python
runs that ``__init__`` whenever any module of the package is imported, so the table is filled
before a config can be built, and the config never imports what is built on it."""


def implement_with(
    controller: Callable[[MPCConfig, ControllerContext], Controller],
    string_response: Callable[[MPCConfig, float, float], FrequencyResponse],
) -> None:
    """Name the controller class and the string response that :class:`MPCConfig` builds
    (called once by the package ``__init__``; a subclass may still override ``build``)."""
    _IMPLEMENTATION["controller"] = controller
    _IMPLEMENTATION["string_response"] = string_response


@register
@dataclass(frozen=True)
class MPCConfig(ControllerConfig):
    """Model predictive CACC with μ-dependent acceleration and jerk limits and V2V previews.

    Prediction model, cost and constraints: :mod:`cacc_mpc.controllers.mpc.model`; the step
    (previews, fallback, speed control): :mod:`cacc_mpc.controllers.mpc.controller`.

    **Jerk bounds** (a function of μ̂): in normal driving the comfort bound
    |u_k − u_{k−1}|/T_s ≤ j_c = ``jerk_comfort_mps3`` both ways (2.5 m/s³, the average jerk
    limit of ISO 15622 for ACC systems). In an emergency (the predecessor's previewed
    acceleration below −``emergency_decel_mps2``, or the braking-distance condition already
    violated now) the downward bound widens so that the brake can reach the grip limit
    within ``brake_rise_time_s``: j_min = −max(j_c, |a_min(μ̂)|/t_rise). On a slippery road
    the grip limit |a_min(μ̂)| = min(5, μ̂ g) is lower, and so is the jerk needed to reach it
    in the same time; a faster rise would only overshoot the tyre's slip peak.
    """

    name = "mpc"
    diagnostic_signals = ("qp_update_time_s", "max_slack_m", "preview_accel_mps2")
    time_gap_s: float = 0.6
    """h [s] of the spacing policy d_min + h·v (the paper's CACC gap)."""
    sample_period_s: float = 0.1
    """T_s [s]: 10 Hz, the rate of the V2V messages it plans on."""
    horizon: int = 50
    """N samples: 5 s at 10 Hz, longer than the lower-level response (≈ 3τ = 1.5 s) plus the
    time to brake 60 km/h at 4.5 m/s² only in part; the braking-distance row covers the rest."""
    standstill_gap_m: float = 2.0
    """d_min [m], shared with the paper's ACC."""
    spacing_error_weight: float = 0.3
    """q_e on e² [1/m²]. The four tracking weights were chosen together on the paper's
    oscillations (h = 0.6 s, lag plant, default channel) for string gains ≤ 1 of every
    follower in L2 and L∞ with the smallest RMS acceleration, then checked in the hard
    braking (see the docs' MPC report); relative to q_v = 3 a 1 m spacing error costs as
    much as a 0.32 m/s relative speed."""
    relative_speed_weight: float = 3.0
    """q_v on Δv² [s²/m²]: velocity matching, the main damping of the spacing loop."""
    accel_weight: float = 5.0
    """q_a on a² [s⁴/m²]: comfort, and the low-pass filtering that attenuates oscillations
    along the string; lower values follow the predecessor more tightly and overshoot it."""
    jerk_weight: float = 0.03
    """r_j on ((u_k − u_{k−1})/T_s)² [s⁶/m²]: small, since the hard jerk bounds limit the
    jerk already; larger values delay the response and raise the string gain."""
    terminal_spacing_error_weight: float = 1.0
    """p_e, extra weight on e_N² (a horizon that ends off the policy costs more)."""
    terminal_relative_speed_weight: float = 1.0
    """p_v, extra weight on Δv_N²."""
    slack_linear_weight: float = 1.0e3
    """w₁ on ε [1/m]: the exact-penalty part (large enough that ε = 0 whenever feasible)."""
    slack_quadratic_weight: float = 1.0e4
    """w₂ on ε² [1/m²]: keeps the QP strictly convex in ε."""
    accel_min_mps2: float = -5.0
    accel_max_mps2: float = 2.0
    """Actuator limits [m/s²], as the paper's a_min^des, a_max^des; the grip limits ±μ̂ g
    narrow them."""
    jerk_comfort_mps3: float = 2.5
    """j_c [m/s³], ISO 15622 comfort jerk."""
    brake_rise_time_s: float = 0.2
    """t_rise [s]: time in which the command may reach the grip limit in an emergency (brake
    assistants build up full pressure in about 0.15–0.3 s; the lower-level lag τ comes on
    top). Measured with the paper's braking leader (−4.5 m/s²) on a μ = 0.4 road, beyond its
    grip (a case scenarios now reject): 0.5 s collided, 0.2 s kept 0.68 m (the paper's CACC
    0.87 m)."""
    emergency_decel_mps2: float = 2.0
    """An emergency is a previewed predecessor deceleration, or the constant deceleration
    min(a_p, 0) − Ṙ²/(2(R − d_min)) that ends the closing at d_min, beyond this [m/s²]
    (ISO 15622 allows an ACC 3.5 m/s²; more than 2 m/s² is no comfort stop) or beyond half
    the grip limit |a_min(μ̂)| where that is lower, a negative braking-distance margin now,
    or a previous solve that needed slack."""
    reaction_time_s: float = 0.2
    """t_r [s] of the braking-distance row: the ego's delay behind a braking predecessor
    beyond the lower-level lag both share (V2V latency, sampling, actuator dead time); the
    paper's τ_s,delay."""
    linearisation_band_mps: float = 2.0
    """β [m/s]: the braking row is exact-conservative for ego speeds within ±β of the
    linearisation speed and rebuilt when the speed leaves the band."""
    degraded_time_gap_s: float | None = None
    """Time gap [s] without fresh V2V data (radar only, ``Mode.SPACING_DEGRADED``), in a QP
    of its own; the larger of it and ``time_gap_s`` is used; None: ``time_gap_s``. A larger
    radar-only gap is safer in a braking without V2V (paper braking at h = 0.6 s: the second
    follower came within 0.4 m of its predecessor; with 1.1 s, within 8 m, measured), but the
    switch is a step in the set-point: under bursty loss (Gilbert–Elliott 10 %, bursts of
    10) it raised the largest L∞ string gain of the T = 20 s oscillation from 1.27 to 4.34
    (measured), so it is off by default."""
    radar_hold_s: float = 0.5
    """After a radar dropout the last valid R, Ṙ are carried on (Ṙ from the predecessor's
    V2V speed if fresh) for this long [s], recorded as ``Mode.SPACING_DEGRADED``; then the
    target counts as lost (speed control)."""
    max_message_age_s: float = 0.5
    """Older V2V messages count as missing: radar-only prediction (five missed broadcasts)."""
    preview_extrapolation: str = "decay"
    """How a broadcast acceleration without a plan is extended over the horizon:
    ``"hold"`` or ``"decay"`` (see :mod:`cacc_mpc.controllers.prediction`)."""
    preview_decay_s: float = 3.0
    """τ_a [s] of the ``"decay"`` extrapolation. With ``"hold"`` (or a short τ_a) the MPC
    behind a vehicle without a plan overshoots its predecessor's acceleration steps (L∞ string
    gain up to 1.19 measured behind the oscillating leader); 3 s keeps it ≤ 1."""
    use_leading_vehicle: bool = False
    """Also use the vehicle two ahead (the paper's two-predecessor topology): the preview is
    min(a_prec,k, a_lead,k−m), the leading vehicle's braking reaching the predecessor
    m = round(τ/T_s) samples later (its lower-level lag)."""
    speed_gain_1ps: float = 0.3
    """k [1/s] of the speed controller u = k(v_set − v), used without a radar target and
    whenever it asks for less than the MPC (a far target, not above the set speed)."""
    solver: str = "daqp"
    """QP solver: ``"daqp"`` (condensed, workspace reused, warm started), ``"osqp"`` (sparse,
    set up once, warm started) or any installed qpsolvers backend (condensed)."""
    backend: str = "native"
    """``"native"``: our QP matrices for ``solver``; ``"casadi"``: the same problem written
    in CasADi (solved by ``casadi_solver``), the readable reference."""
    casadi_solver: str = "ipopt"
    """CasADi plugin for ``backend="casadi"`` (``"ipopt"`` or a conic plugin such as
    ``"qpoases"``, ``"osqp"``)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        n = type(self).__name__
        check_int(f"{n}.horizon", self.horizon, 2)
        check_positive(f"{n}.standstill_gap_m", self.standstill_gap_m)
        for field in (
            "spacing_error_weight",
            "relative_speed_weight",
            "accel_weight",
            "terminal_spacing_error_weight",
            "terminal_relative_speed_weight",
            "reaction_time_s",
        ):
            check_nonnegative(f"{n}.{field}", getattr(self, field))
        for field in (
            "jerk_weight",
            "slack_linear_weight",
            "slack_quadratic_weight",
            "jerk_comfort_mps3",
            "brake_rise_time_s",
            "emergency_decel_mps2",
            "linearisation_band_mps",
            "max_message_age_s",
            "radar_hold_s",
            "preview_decay_s",
            "speed_gain_1ps",
        ):
            check_positive(f"{n}.{field}", getattr(self, field))
        if check_finite(f"{n}.accel_min_mps2", self.accel_min_mps2) >= 0.0:
            raise ConfigError(f"{n}.accel_min_mps2 must be < 0, got {self.accel_min_mps2!r}")
        check_positive(f"{n}.accel_max_mps2", self.accel_max_mps2)
        if self.preview_extrapolation not in EXTRAPOLATIONS:
            raise ConfigError(
                f"{n}.preview_extrapolation must be one of {EXTRAPOLATIONS}, got {self.preview_extrapolation!r}"
            )
        check_bool(f"{n}.use_leading_vehicle", self.use_leading_vehicle)
        if self.degraded_time_gap_s is not None:
            check_positive(f"{n}.degraded_time_gap_s", self.degraded_time_gap_s)
        if self.backend not in BACKENDS:
            raise ConfigError(f"{n}.backend must be one of {BACKENDS}, got {self.backend!r}")
        from .solvers import check_solver_name

        check_solver_name(f"{n}.solver", self.solver, self.backend, self.casadi_solver)

    def string_transfer_function(self, lag_s: float, delay_s: float) -> FrequencyResponse:
        """The sampled-data Γ of the MPC's unconstrained law
        (:class:`~cacc_mpc.controllers.mpc.linear.SampledStringResponse`)."""
        return _IMPLEMENTATION["string_response"](self, lag_s, delay_s)

    def build(self, context: ControllerContext) -> Controller:
        """The :class:`~cacc_mpc.controllers.mpc.controller.MPCController` of one vehicle."""
        return _IMPLEMENTATION["controller"](self, context)


def weights_of(config: MPCConfig) -> Weights:
    """The cost weights of ``config``."""
    return Weights(
        spacing_error=config.spacing_error_weight,
        relative_speed=config.relative_speed_weight,
        accel=config.accel_weight,
        jerk=config.jerk_weight,
        terminal_spacing_error=config.terminal_spacing_error_weight,
        terminal_relative_speed=config.terminal_relative_speed_weight,
        slack_linear=config.slack_linear_weight,
        slack_quadratic=config.slack_quadratic_weight,
    )


def build_qp(config: MPCConfig, lag_s: float) -> CondensedQP:
    """The condensed QP of ``config`` for a vehicle with lower-level lag ``lag_s``."""
    return CondensedQP(
        time_gap_s=config.time_gap_s,
        lag_s=lag_s,
        step_s=config.sample_period_s,
        horizon=config.horizon,
        weights=weights_of(config),
        standstill_gap_m=config.standstill_gap_m,
        reaction_time_s=config.reaction_time_s,
        speed_band_mps=config.linearisation_band_mps,
    )
