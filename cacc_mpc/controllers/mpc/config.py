"""Settings of the model predictive controller (registered as ``"mpc"``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from ...errors import ConfigError
from ...validation import BOOLEAN, NONNEGATIVE, POSITIVE, Constraints, Instance, Integer, Interval, Options, OrNone
from ..base import ControllerContext, register
from ..lead_estimator import DEFAULT_JERK_PSD_M2PS5
from ..prediction import EXTRAPOLATIONS
from ..settings import CruiseSettings, SpacingSettings, V2VSettings
from .condensed import CondensedQP, Weights
from .connected import credit_rate_mps2, lag_credit_m
from .model import stopping_distance_m

if TYPE_CHECKING:
    from collections.abc import Callable
    from typing import Any

    from ...freqresp import FrequencyResponse
    from ..base import Controller

BACKENDS = ("native", "casadi")
TERMINAL_COSTS = ("dare", "diagonal")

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
@dataclass(frozen=True, kw_only=True)
class MPCConfig(CruiseSettings, V2VSettings, SpacingSettings):
    """Model predictive CACC with μ-dependent acceleration and jerk limits and V2V previews.

    Prediction model, cost and constraints: :mod:`cacc_mpc.controllers.mpc.model`; the step
    (previews, fallback, speed control): :mod:`cacc_mpc.controllers.mpc.controller`. Shared
    fields: :mod:`cacc_mpc.controllers.settings`; defaults h = 0.6 s (the paper's CACC gap)
    and T_s = 0.1 s (10 Hz, the rate of the V2V messages it plans on). The cruise law
    k (v_set − v) runs without a radar target and whenever it asks for less than the MPC (a
    far target, not above the set speed); the command limits are narrowed by the grip
    limits ±μ̂ g.

    **Jerk bounds** (a function of μ̂, both directions): the comfort bound
    |u_k − u_{k−1}|/T_s ≤ j_c(μ̂) = j_c·|a_min(μ̂)|/|a_min| with j_c = ``jerk_comfort_mps3``
    (2.5 m/s³, the average jerk limit of ISO 15622 for ACC systems) and a_min(μ̂) = max(a_min,
    −μ̂ g): the time j_c/|a_min| = 2 s in which a comfort braking reaches the grip limit is the
    same on every road, so on ice the command also rises and falls in proportion to what the
    tyres can carry. In an emergency (module :mod:`.controller`) the downward bound widens so
    that the brake reaches the emergency limit a_e(μ̂) = max(``emergency_accel_min_mps2``,
    −μ̂ g) within ``brake_rise_time_s``: j_min = −max(j_c(μ̂), |a_e(μ̂)|/t_rise); a faster rise
    would only overshoot the tyre's slip peak. The jerk rows start from the command applied
    last; when the new bounds leave no first command within both the jerk and the input
    bounds (after a drop of μ̂, or when an emergency ends below the normal limit), the jerk
    bound of that one move is relaxed by the least amount that reaches the input bounds
    (the input bounds are the tyre's, the jerk bound is comfort), recorded as
    ``jerk_relaxation_mps3``.

    **Diagnostics** per step: ``qp_update_time_s``; ``max_slack_m`` (the larger of the gap and
    the braking slack); ``preview_accel_mps2``; ``gap_slack_m``, ``braking_slack_m``,
    ``standstill_slack_mps`` (each row class's slack); ``dead_time_s`` (the braking rows' t_d);
    ``jerk_relaxation_mps3``; ``emergency`` (1 in an emergency, else 0); ``lag_credit_m`` (the
    connected credit the braking rows use now, :mod:`.connected`); ``exposure_m`` (how far the
    honest margin, with the credit the newest message still gives, falls short while the
    credit in force is released: the gap the car lacks against the worst case);
    ``credit_withdrawn`` (1 while the radar contradicts the predecessor's messages);
    ``jerk_max_mps3`` (the upward jerk bound in force: the comfort jerk, or the fast release of
    a brake harder than a credited predecessor's broadcast braking).
    """

    name = "mpc"
    diagnostic_signals = (
        "qp_update_time_s",
        "max_slack_m",
        "preview_accel_mps2",
        "gap_slack_m",
        "braking_slack_m",
        "standstill_slack_mps",
        "dead_time_s",
        "jerk_relaxation_mps3",
        "emergency",
        "lag_credit_m",
        "exposure_m",
        "credit_withdrawn",
        "jerk_max_mps3",
    )
    time_gap_s: float = 0.6
    sample_period_s: float = 0.1
    horizon: int = 50
    """N samples: 5 s at 10 Hz, longer than the lower-level response (≈ 3τ = 1.5 s) plus the
    time to brake 60 km/h at 4.5 m/s² only in part; the braking-distance row covers the rest."""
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
    """p_e, extra weight on e_N² with ``terminal_cost="diagonal"`` (a horizon that ends off
    the policy costs more)."""
    terminal_relative_speed_weight: float = 1.0
    """p_v, extra weight on Δv_N² with ``terminal_cost="diagonal"``."""
    slack_linear_weight: float = 1.0e3
    """w₁ on ε [1/m]: the exact-penalty part (large enough that ε = 0 whenever feasible)."""
    slack_quadratic_weight: float = 1.0e4
    """w₂ on ε² [1/m²]: keeps the QP strictly convex in ε. The gap and the braking rows have
    a slack each with these weights, the standstill row one in m/s with its own."""
    standstill_slack_linear_weight: float = 1.0e3
    """w₁ on the standstill slack [s/m] (exact penalty of v_k ≥ 0)."""
    standstill_slack_quadratic_weight: float = 1.0e4
    """w₂ on the standstill slack [s²/m²]."""
    terminal_cost: str = "dare"
    """``"dare"``: the terminal weight solves the Riccati equation of the unconstrained problem
    (:func:`~.model.terminal_weight`); ``"diagonal"``: the extra weights p_e, p_v below."""
    jerk_comfort_mps3: float = 2.5
    """j_c [m/s³], ISO 15622 comfort jerk."""
    brake_rise_time_s: float = 0.2
    """t_rise [s]: time in which the command may reach the grip limit in an emergency (brake
    assistants build up full pressure in about 0.15–0.3 s; the lower-level lag τ comes on
    top). Chosen with the paper's braking leader (−4.5 m/s²) on a road beyond its grip, where
    a rise of 0.5 s ended in a collision and 0.2 s kept a margin."""
    emergency_decel_mps2: float = 2.0
    """An emergency is a previewed predecessor deceleration, or the constant deceleration
    min(a_p, 0) − Ṙ²/(2(R − d_min)) that ends the closing at d_min, beyond this [m/s²]
    (ISO 15622 allows an ACC 3.5 m/s²; more than 2 m/s² is no comfort stop) or beyond half
    the grip limit |a_min(μ̂)| where that is lower, a negative braking-distance margin now,
    or a previous solve that needed slack."""
    reaction_time_s: float = 0.1
    """The fixed part of the braking rows' dead time t_d [s]: the ego acts on what it measures
    at its next sample (T_s). With ``message_age_margin`` the age of the newest V2V message
    whose preview the step uses is added at every step (the predecessor may have begun braking
    just after sending it). Always added: half the time the command needs to ramp to the
    emergency limit at the emergency jerk (a linear ramp loses the speed a step delayed by half
    of it would). The lower-level lag is a separate term of the stopping distance
    (:func:`~.model.stopping_distance_m`)."""
    emergency_accel_min_mps2: float = -9.81
    """Lowest command in an emergency [m/s²], the emergency authority. Normal driving keeps
    the paper's −5 m/s²; an emergency (a braking predecessor, a closing that needs more than
    the comfort deceleration, a negative braking margin) may brake to the tyre limit as an
    automatic emergency brake does (1 g on dry asphalt). The prediction model and the braking
    rows take the ego's braking as b_e = |a_e(μ̂)|, a_e(μ̂) = max(this, −μ̂ g), the least the
    tyres give if μ̂ does not overrate the grip; full braking as the model sees it (a command
    at a_e(μ̂)) commands this authority itself and the tyres (ABS) limit it, so a μ̂ below the
    true μ does not cap the brake (the recorded command shows the authority, the acceleration
    what the tyres gave). The predecessor is assumed to brake at b_p = max(μ̂ g, b_e, its
    declared limit, the braking it is broadcast or measured doing)."""
    linearisation_band_mps: float = 2.0
    """β [m/s]: the braking row is exact-conservative for ego speeds within ±β of the
    linearisation speed and rebuilt when the speed leaves the band."""
    degraded_time_gap_s: float | None = None
    """Time gap [s] without a trusted V2V message (none younger than ``max_message_age_s``:
    radar only, ``Mode.SPACING_DEGRADED``), in a QP
    of its own; the larger of it and ``time_gap_s`` is used; None: ``time_gap_s``. A larger
    radar-only gap is safer in a braking without V2V, but the switch is a step in the
    set-point, which under bursty loss (Gilbert–Elliott) raises the string gains of the
    oscillations several-fold, so it is off by default."""
    preview_max_age_s: float = 2.0
    """A V2V message feeds the preview until it is this old [s] (``max_message_age_s``, 0.5 s,
    is the age up to which it is trusted in an emergency): a plan covers the whole horizon
    N·T_s (past its end its last value is held), and an extrapolated acceleration decays from
    its send time, so an old message counts less by itself. Under Gilbert–Elliott bursts a
    predecessor's newest message is often 0.5–1.4 s old; dropping it at 0.5 s switched the
    follower to the radar-only preview and back within a second, a step that raised car 1's
    L∞ string gain to 1.23 at h = 1.0 s (T = 40 s oscillation, 20 ms latency, 30 % bursty
    loss, seed 0; 1.05 with 1 s, 0.998 with 2 s: the run this value was chosen on). A message
    older than ``max_message_age_s`` is not trusted: the step is radar only but for the
    preview of normal driving (``Mode.SPACING_DEGRADED``, the radar-only QP), and the braking
    the radar measures, not the message, raises an emergency and is held in it (a braking
    after the message was sent is not in it)."""
    preview_extrapolation: str = "decay"
    """How a broadcast acceleration without a plan is extended over the horizon:
    ``"hold"`` or ``"decay"`` (see :mod:`cacc_mpc.controllers.prediction`)."""
    preview_decay_s: float = 3.0
    """τ_a [s] of the ``"decay"`` extrapolation. With ``"hold"`` (or a short τ_a) the MPC
    behind a vehicle without a plan overshoots its predecessor's acceleration steps (an L∞
    string gain above 1 behind the oscillating leader); 3 s keeps it ≤ 1."""
    use_leading_vehicle: bool = False
    """Also use the vehicle two ahead (the paper's two-predecessor topology): the preview is
    min(a_prec,k, a_lead,k−m), the leading vehicle's braking reaching the predecessor
    m = round(τ/T_s) samples later (its lower-level lag)."""
    solver: str = "daqp"
    """QP solver: ``"daqp"`` (condensed, workspace reused, warm started), ``"osqp"`` (sparse,
    set up once, warm started) or any installed qpsolvers backend (condensed)."""
    backend: str = "native"
    """``"native"``: our QP matrices for ``solver``; ``"casadi"``: the same problem written
    in CasADi (solved by ``casadi_solver``), the readable reference."""
    keep_safe_gap: bool = True
    """Plan on the gap a stop needs where it exceeds d_min + h v: the cost's spacing policy is d_q +
    h_q v with h_q = max(h, τ̂ + t_r + ½ t_rise (1 + a_max/|a_e|) + 0.1 s) (the braking rows'
    dead time and the lag, plus one sample period with ``message_age_margin``; 0.82 s at the
    defaults) and d_q = d_min + ½ b_e τ̂² + β²/(2 b_e) + 0.5 m (:func:`planning_time_gap_s`), so
    that in steady following the braking rows are slack and the loop is the linear one at h_q;
    results still measure the spacing error against d_min + h v. False: the cost keeps d_min + h
    v and the braking rows hold the car back wherever that is closer than a stop needs
    (measured: a limit cycle of the command on the active rows in the oscillations)."""
    message_age_margin: bool = False
    """Add the age δ of the predecessor's newest message to the braking rows' dead time (and
    one sample period for it to the planning gap). Off by default: the rows take the
    predecessor's speed from the radar, which is current, so a braking the preview has not
    shown yet is seen at the ego's next sample, within the fixed dead time T_s; a message's
    age makes only the preview older, which the extrapolation discounts already (its decay
    runs from the send time). With it on, every late or lost message (δ ≈ 0.2 s) raises the
    required gap by about δ·v at once and the car backs off: in the paper's oscillations a
    follower's L∞ string gain rose to 1.3 (measured, default channel, seed 0)."""
    model_lag_s: float | None = None
    """τ̂ [s], the lower-level lag of the MPC's prediction model; None: the plant's nominal lag
    (``ControllerContext.lag_s``). Set it to study a model mismatch (a plant slower or faster
    than the model the MPC plans with)."""
    model_lag_max_s: float | None = None
    """τ_e [s], the upper end of the lag interval [τ̂, τ_e] the braking rows and the planning
    gap take for the ego's own slowest stop (the prediction model keeps τ̂); None: 1.2 τ̂.
    A lower level's lag is identified from step responses and varies with speed, gear and
    load; 20 % covers the spread of a lag identified on one car across its operating points
    (the detailed plant's identified lag: :func:`cacc_mpc.plants.identify_lag`) and costs
    (τ_e − τ̂)·v of gap (0.1 s at τ̂ = 0.5 s). A plant slower than τ_e is outside what the
    rows guarantee."""
    v2v_credit: bool = True
    """Credit the predecessor's declared lag and braking limit in the braking rows
    (:mod:`.connected`) while its message agrees with the radar, and plan on the gap those
    connected rows need (:func:`connected_time_gap_s`). False: the rows of the second
    iteration (a lag-free predecessor at μ̂ g) and the radar-only planning gap always."""
    v2v_speed_tolerance_mps: float = 0.6
    """How far the message's speed, carried to now, may differ from the radar's v + Ṙ before
    the credit is withdrawn [m/s]: three standard deviations of an ordinary automotive
    radar's range-rate noise (σ ≈ 0.2 m/s), on top of what the predecessor may have changed
    since sending (:func:`~.connected.message_disagrees`). A noisier radar of the vehicle
    (``RadarConfig.range_rate_noise_std_mps``) widens it to
    :data:`~.controller.TRUST_NOISE_SIGMAS` of its σ: at 0.6 m/s behind a radar of σ 0.3 m/s
    the credit was withdrawn at 43 % of the steps (a 2σ test), and the switching cost the last
    car 0.12 m of its d_min in a radar-and-V2V stop on μ = 0.3."""
    v2v_accel_tolerance_mps2: float = 1.0
    """How much harder than the message allows the radar must be sure the predecessor brakes
    before the credit is withdrawn [m/s²]: the radar filter's upper bound â_p + k σ_a
    (``lead_accel_confidence_sigmas``) below the message's floor by this much. The bound
    carries the radar's noise, so this margin covers only what the filter's lag and model
    miss: at 1 m/s² a leader hiding its stop at 0.95 μ g on μ = 0.4 is caught in 0.3 s and
    stopped for; 3 m/s² on the three-sample slope of v + Ṙ (the earlier test) let it hide
    for 2 s and the car collided. No withdrawal in the oscillations at σ_Ṙ = 0.2 m/s
    (measured)."""
    credit_release_rate_mps: float = 1.0
    """When the honest credit shrinks (an ageing message, an outage) the credit the rows use
    falls at most this fast [m/s], so that the car opens its gap at a comfortable rate instead
    of an emergency braking; the honest shortfall meanwhile is the exposure (diagnostic
    ``exposure_m``). A withdrawn credit (the radar contradicts the message) goes at once."""
    connected_age_allowance_s: float = 0.1
    """The message age δ the connected planning gap allows for [s]: one broadcast period
    (10 Hz CAM, ETSI EN 302 637-2); with a 5G latency of tens of ms the newest message is
    mostly younger. Older messages shrink the credit and the rows hold the car back."""
    casadi_solver: str = "ipopt"
    """CasADi plugin for ``backend="casadi"`` (``"ipopt"`` or a conic plugin such as
    ``"qpoases"``, ``"osqp"``)."""
    lead_jerk_psd_m2ps5: float = DEFAULT_JERK_PSD_M2PS5
    """q [m²/s⁵], the white-noise jerk density of the radar target's Kalman filter
    (:mod:`cacc_mpc.controllers.lead_estimator`, where the value is reasoned), which gives the
    predecessor's acceleration without a trusted message; its measurement noise is the
    radar's (``ControllerContext.radar``, with a floor under an ideal radar's zeros)."""
    lead_accel_confidence_sigmas: float = 2.0
    """k: without a trusted message the braking ahead is the filter's estimate â_p where it is
    sure at k standard deviations that the predecessor brakes (â_p + k σ_a < 0; one-sided
    97.7 % at k = 2), else 0: an emergency is raised by a braking told from the noise."""

    constraints: ClassVar[Constraints] = {
        "radar_hold_s": POSITIVE,
        "horizon": Integer(2),
        "spacing_error_weight": NONNEGATIVE,
        "relative_speed_weight": NONNEGATIVE,
        "accel_weight": NONNEGATIVE,
        "jerk_weight": POSITIVE,
        "terminal_spacing_error_weight": NONNEGATIVE,
        "terminal_relative_speed_weight": NONNEGATIVE,
        "slack_linear_weight": POSITIVE,
        "slack_quadratic_weight": POSITIVE,
        "jerk_comfort_mps3": POSITIVE,
        "brake_rise_time_s": POSITIVE,
        "emergency_decel_mps2": POSITIVE,
        "reaction_time_s": NONNEGATIVE,
        "emergency_accel_min_mps2": Interval(high="accel_min_mps2", reason="at most the normal accel_min_mps2"),
        "standstill_slack_linear_weight": POSITIVE,
        "standstill_slack_quadratic_weight": POSITIVE,
        "terminal_cost": Options(TERMINAL_COSTS),
        "linearisation_band_mps": POSITIVE,
        "degraded_time_gap_s": OrNone(POSITIVE),
        "model_lag_s": OrNone(POSITIVE),
        "model_lag_max_s": OrNone(POSITIVE),
        "v2v_credit": BOOLEAN,
        "v2v_speed_tolerance_mps": POSITIVE,
        "v2v_accel_tolerance_mps2": POSITIVE,
        "credit_release_rate_mps": POSITIVE,
        "connected_age_allowance_s": NONNEGATIVE,
        "keep_safe_gap": BOOLEAN,
        "message_age_margin": BOOLEAN,
        "preview_max_age_s": Interval(low="max_message_age_s", reason="at least max_message_age_s"),
        "preview_extrapolation": Options(EXTRAPOLATIONS),
        "preview_decay_s": POSITIVE,
        "use_leading_vehicle": BOOLEAN,
        "backend": Options(BACKENDS),
        "solver": Instance(str, "solver name"),
        "casadi_solver": Instance(str, "CasADi plugin name"),
        "lead_jerk_psd_m2ps5": POSITIVE,
        "lead_accel_confidence_sigmas": NONNEGATIVE,
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        from .solvers import check_solver_name

        check_solver_name(f"{type(self).__name__}.solver", self.solver, self.backend, self.casadi_solver)

    def string_transfer_function(self, lag_s: float, delay_s: float) -> FrequencyResponse:
        """The sampled-data Γ of the MPC's unconstrained law at the time gap it plans on
        (:class:`~cacc_mpc.controllers.mpc.linear.SampledStringResponse`)."""
        return _IMPLEMENTATION["string_response"](connected_config(self, lag_s), lag_s, delay_s)

    def equilibrium_gap_m(
        self, speed_mps: float, lag_s: float = 0.5, *, predecessor_declares_lag: bool = True
    ) -> float:
        """The gap the MPC settles at behind a predecessor at constant ``speed_mps`` on a dry
        road (b_e = |a_e|), its plant's lag ``lag_s``. With ``v2v_credit`` and a predecessor
        that declares its lag (``predecessor_declares_lag``: a connected follower on a lag
        plant; an imposed leader declares one only with ``LeaderSpec.lag_s``), messages
        ``connected_age_allowance_s`` old: the larger of d_min + h_c v
        (:func:`connected_time_gap_s`) and what the connected rows need there
        (:func:`connected_rows_gap_m`); else, with no lag to credit, d_q + h_q v [m] plus the
        standstill offset of the planning gap."""
        if self.v2v_credit and self.keep_safe_gap and predecessor_declares_lag:
            h_c = connected_time_gap_s(self, lag_s)
            return max(self.standstill_gap_m + h_c * speed_mps, connected_rows_gap_m(self, speed_mps, lag_s))
        h_q = planning_time_gap_s(self, lag_s)
        if not self.keep_safe_gap:
            return self.standstill_gap_m + h_q * speed_mps
        tau, b = model_lag_max_of(self, lag_s), abs(self.emergency_accel_min_mps2)
        beta = self.linearisation_band_mps
        offset = 0.5 * b * tau * tau + beta * beta / (2.0 * b) + SAFE_STANDSTILL_MARGIN_M
        return self.standstill_gap_m + offset + h_q * speed_mps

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
        standstill_slack_linear=config.standstill_slack_linear_weight,
        standstill_slack_quadratic=config.standstill_slack_quadratic_weight,
        terminal_cost=config.terminal_cost,
    )


def model_lag_of(config: MPCConfig, plant_lag_s: float) -> float:
    """τ̂ of the prediction model: ``config.model_lag_s``, or the plant's lag when that is None."""
    return plant_lag_s if config.model_lag_s is None else config.model_lag_s


LAG_INTERVAL_FACTOR = 1.2
"""τ_e = this × τ̂ when ``model_lag_max_s`` is None (see that field)."""


def model_lag_max_of(config: MPCConfig, plant_lag_s: float) -> float:
    """τ_e, the upper end of the lag interval: ``model_lag_max_s`` or 1.2 τ̂; a
    :class:`~cacc_mpc.errors.ConfigError` when it is below τ̂."""
    tau = model_lag_of(config, plant_lag_s)
    if config.model_lag_max_s is None:
        return LAG_INTERVAL_FACTOR * tau
    if config.model_lag_max_s < tau:
        raise ConfigError(
            f"MPCConfig.model_lag_max_s={config.model_lag_max_s!r} is below the model's lag {tau!r} s "
            "(the upper end of the lag interval [model_lag_s, model_lag_max_s])"
        )
    return float(config.model_lag_max_s)


SAFE_GAP_MARGIN_S = 0.1
"""Added to the planning time gap h_q [s] (:attr:`MPCConfig.keep_safe_gap`)."""
SAFE_STANDSTILL_MARGIN_M = 0.5
"""Added to the planning standstill gap d_q [m]."""


def planning_time_gap_s(config: MPCConfig, plant_lag_s: float) -> float:
    """h_q, the time gap the MPC plans on (:attr:`MPCConfig.keep_safe_gap`) [s]."""
    if not config.keep_safe_gap:
        return config.time_gap_s
    brake = abs(config.emergency_accel_min_mps2)
    ramp_s = config.brake_rise_time_s * (1.0 + max(config.accel_max_mps2, 0.0) / brake)
    age_allowance = config.sample_period_s if config.message_age_margin else 0.0
    dead_time = config.reaction_time_s + age_allowance + 0.5 * ramp_s
    return max(config.time_gap_s, model_lag_max_of(config, plant_lag_s) + dead_time + SAFE_GAP_MARGIN_S)


def connected_time_gap_s(config: MPCConfig, plant_lag_s: float) -> float:
    """h_c, the time gap the MPC plans on with a fresh, trusted message [s]:
    max(h, t_d + δ_a + (τ_e − τ̂) + 0.1 s) with t_d = t_r + ½ t_rise (1 + a_max/|a_e|) the
    rows' dead time, δ_a = ``connected_age_allowance_s`` and τ_e − τ̂ the lag interval's width.

    Behind a predecessor declaring the ego's lag τ̂ the rows need about
    R − d_min ≥ (t_d + δ)·v + (τ_e − τ̂)·v + ½ b_e τ_e² + ½ b_p τ̂² + β²/(2 b_e) in steady
    following (:mod:`.connected`: the lag delays the predecessor's stop as it delays the ego's,
    and a message δ old shrinks that credit by about δ·v); the constant ≈ 3 m is left to the
    rows (they hold the car back below ≈ 10 m/s at h = 0.6 s), so that the gap follows h
    where h is enough (0.52 s at the defaults). ``v2v_credit`` False: the radar-only gap."""
    if not config.v2v_credit or not config.keep_safe_gap:
        return planning_time_gap_s(config, plant_lag_s)
    brake = abs(config.emergency_accel_min_mps2)
    ramp_s = config.brake_rise_time_s * (1.0 + max(config.accel_max_mps2, 0.0) / brake)
    dead_time = config.reaction_time_s + 0.5 * ramp_s + config.connected_age_allowance_s
    width = model_lag_max_of(config, plant_lag_s) - model_lag_of(config, plant_lag_s)
    return max(config.time_gap_s, dead_time + width + SAFE_GAP_MARGIN_S)


def connected_rows_gap_m(config: MPCConfig, speed_mps: float, plant_lag_s: float) -> float:
    """The gap [m] the connected braking rows need in steady following at ``speed_mps`` on a
    dry road behind a predecessor declaring the ego's lag τ̂ and braking b = |a_e|, its
    message ``connected_age_allowance_s`` old: d_min + D_e(v, 0) − v²/(2b) − C(v) + β²/(2b),
    D_e with the rows' dead time and τ_e (:func:`~.model.stopping_distance_m`), C the lag
    credit (:func:`~.connected.lag_credit_m`), plus :data:`SAFE_STANDSTILL_MARGIN_M`."""
    b = abs(config.emergency_accel_min_mps2)
    ramp_s = config.brake_rise_time_s * (1.0 + max(config.accel_max_mps2, 0.0) / b)
    dead_time = config.reaction_time_s + 0.5 * ramp_s
    tau, tau_e, beta = (
        model_lag_of(config, plant_lag_s),
        model_lag_max_of(config, plant_lag_s),
        config.linearisation_band_mps,
    )
    stop = float(stopping_distance_m(speed_mps, 0.0, dead_time, tau_e, b))
    rate = credit_rate_mps2(0.0, config.connected_age_allowance_s, tau, b)
    credit = float(lag_credit_m(speed_mps, rate, tau, b))
    need = stop - speed_mps * speed_mps / (2.0 * b) - credit + beta * beta / (2.0 * b)
    return config.standstill_gap_m + need + SAFE_STANDSTILL_MARGIN_M


def connected_config(config: MPCConfig, plant_lag_s: float) -> MPCConfig:
    """``config`` as the MPC plans with a trusted message: the time gap of
    :func:`connected_time_gap_s`, e measured from d_min + h_c v (its QP is built without the
    planning offset, ``reference_offset=False``); ``v2v_credit`` False: :func:`planning_config`."""
    if not config.v2v_credit or not config.keep_safe_gap:
        return planning_config(config, plant_lag_s)
    planned = config.replace(time_gap_s=connected_time_gap_s(config, plant_lag_s))
    if not isinstance(planned, MPCConfig):  # replace keeps the class; for the type checker
        raise TypeError(type(planned).__name__)
    return planned


def planning_config(config: MPCConfig, plant_lag_s: float) -> MPCConfig:
    """``config`` with the time gap it plans on (:func:`planning_time_gap_s`)."""
    planned = config.replace(time_gap_s=planning_time_gap_s(config, plant_lag_s))
    if not isinstance(planned, MPCConfig):  # replace keeps the class; for the type checker
        raise TypeError(type(planned).__name__)
    return planned


def build_qp(config: MPCConfig, lag_s: float, *, reference_offset: bool | None = None) -> CondensedQP:
    """The condensed QP of ``config`` for a vehicle with lower-level lag ``lag_s`` (the
    model's lag wins when ``config.model_lag_s`` is set); its braking rows take the lag
    interval's upper end (:func:`model_lag_max_of`). ``reference_offset``: measure e from
    d_q + h v (True) or d_min + h v (False); None: ``config.keep_safe_gap``."""
    offset = config.keep_safe_gap if reference_offset is None else reference_offset
    return CondensedQP(
        time_gap_s=config.time_gap_s,
        lag_s=model_lag_of(config, lag_s),
        step_s=config.sample_period_s,
        horizon=config.horizon,
        weights=weights_of(config),
        standstill_gap_m=config.standstill_gap_m,
        reaction_time_s=config.reaction_time_s,
        speed_band_mps=config.linearisation_band_mps,
        reference_margin_m=SAFE_STANDSTILL_MARGIN_M if offset else None,
        brake_lag_s=model_lag_max_of(config, lag_s),
    )
