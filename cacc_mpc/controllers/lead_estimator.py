"""A Kalman filter of the radar target's motion: the lead's acceleration and its variance.

The radar measures the bumper gap R and the range rate Ṙ = v_p − v; the ego's INS gives its
own speed v, so every sample measures the lead's speed v_p = v + Ṙ directly. The lead's
acceleration a_p is never measured: differencing v + Ṙ turns a range-rate noise σ into an
acceleration noise of σ√2/T (2.8 m/s² at σ = 0.2 m/s and 10 Hz). Production ACCs and
openpilot's radar tracks (``radard``: a two-state Kalman filter on v_lead = v_ego + v_rel per
radar track id, a new track whenever the id changes) estimate it with a Kalman filter on a
kinematic model instead; this module does the same with the filter's covariance kept, so that
a caller can act on a *confident* estimate only.

**Model** (Bar-Shalom, Li and Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, Wiley 2001, §6.2.3 and §6.3.3: the *continuous white-noise jerk* or Wiener-process
acceleration model). State x = [R, v_p, a_p] (gap [m], lead speed [m/s], lead acceleration
[m/s²]); the lead's jerk is white noise of power spectral density q [m²/s⁵]; over a sample of
length T, with the ego's displacement Δs_e over it (the INS speed, trapezoidal: exact for a
constant ego acceleration):

    x_{k+1} = F x_k − [Δs_e, 0, 0]ᵀ + w_k,   F = [[1, T, T²/2], [0, 1, T], [0, 0, 1]],

    Q = E[w wᵀ] = q·[[T⁵/20, T⁴/8, T³/6], [T⁴/8, T³/3, T²/2], [T³/6, T²/2, T]].

**Measurements** z = [R, v + Ṙ] = H x + ν, H = [[1, 0, 0], [0, 1, 0]], with independent
Gaussian noise of std σ_R and σ_Ṙ (the radar's range and range-rate noise;
:meth:`LeadEstimator.for_radar` puts a floor under an ideal radar's zeros). The two rows are
independent, so the update is applied one scalar row after the other, which is the joint
update exactly: for row i with innovation y = z_i − x_i and S = P_ii + σ_i²,

    K = P e_i / S,   x ← x + K y,   P ← P − K (e_iᵀ P).

A dropout (no measurement) is a prediction only, so the variance grows while the radar is
blind. A *new track* starts when the target id changes (a cut-in or a cut-out is a jump of
R and v + Ṙ, no braking) or when the track has not been measured for ``max_coast_s``: x_0 =
[R, v + Ṙ, 0], P_0 = diag(σ_R², σ_Ṙ², σ_a0²), the first measurement with a prior N(0, σ_a0²)
on the acceleration. Without a range reading (NaN) only the speed row updates, and a track
whose gap is unknown keeps R = NaN: the [v_p, a_p] block of the filter does not depend on
the gap (F is upper triangular and the speed row does not see R), so the lead's acceleration
and its variance are those of the speed-only filter openpilot runs.

**Choice of q.** Bar-Shalom's rule for this model (§6.3.3) takes √(q T) of the order of
0.5–1 times the largest change of the acceleration in one sample. A car's brake builds up
through its lower-level lag τ: a step to −μg = −7.8 m/s² through τ = 0.5 s changes a_p by
up to 1.6 m/s² in the first 0.1 s, typical brakings far less; q = 3 m²/s⁵ (√(qT) = 0.55 m/s²)
is the lower end of the rule; the steady estimate's σ_a is then 0.82 m/s² behind a
σ_Ṙ = 0.2 m/s radar and 0.46 m/s² at the floor σ_Ṙ = 0.03 m/s, where a step of the lead's
acceleration to −2.94 m/s² reads −2.07 m/s² one sample later and −2.99 m/s² two samples
later (the three-sample slope it replaces: −1.47 and −2.94); 10 m²/s⁵ would follow a braking
faster but raise σ_a by half (1.26 m/s² at σ_Ṙ = 0.2 m/s) (:data:`DEFAULT_JERK_PSD_M2PS5`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from ..errors import check_nonnegative, check_positive

if TYPE_CHECKING:
    from ..sensors import RadarConfig

DEFAULT_JERK_PSD_M2PS5 = 3.0
"""q [m²/s⁵], the power spectral density of the lead's white-noise jerk (module docstring)."""
RANGE_NOISE_FLOOR_M = 0.1
"""σ_R floor [m] for a radar whose range noise is set to 0: the range accuracy of a
long-range 77 GHz ACC radar near its axis (Continental ARS 408-21 data sheet: ±0.10 m at
short range, ±0.40 m at long range). A filter told that a reading is exact would trust every
sample completely and estimate nothing."""
RANGE_RATE_NOISE_FLOOR_MPS = 0.03
"""σ_Ṙ floor [m/s] for a radar whose range-rate noise is set to 0: 0.1 km/h, the velocity
accuracy of the same data sheet."""
INITIAL_ACCEL_STD_MPS2 = 5.0
"""σ_a0 [m/s²], the prior std of a new track's acceleration: half of 1 g, so that a newly
seen car may be braking as hard as a tyre lets it (about 2σ)."""
MAX_COAST_S = 1.0
"""A track not measured for longer than this [s] is dropped and the next reading starts a
new one (the radar hold of the laws is 0.5 s; a target seen again after a second is treated
as a new car)."""


class LeadEstimate(NamedTuple):
    """The filter's estimate after a sample (module docstring)."""

    gap_m: float
    """R̂ [m] (NaN while the track has no range reading)."""
    speed_mps: float
    """v̂_p [m/s]."""
    accel_mps2: float
    """â_p [m/s²]."""
    accel_var_m2ps4: float
    """Var(â_p) [m²/s⁴], the filter's P₃₃."""
    n_updates: int
    """Measured samples in the current track."""

    @property
    def accel_std_mps2(self) -> float:
        """σ_a = √P₃₃ [m/s²]."""
        return math.sqrt(self.accel_var_m2ps4)

    def confident_braking_mps2(self, sigmas: float) -> float:
        """â_p [m/s²] where the estimate is sure at k = ``sigmas`` standard deviations that
        the lead brakes (â_p + k σ_a < 0), else 0: a braking is acted on only once it is
        told from the noise, and then at its best estimate (the bound â_p + k σ_a itself
        would understate every braking by k σ_a)."""
        a = self.accel_mps2
        return a if a + sigmas * self.accel_std_mps2 < 0.0 else 0.0


NO_ESTIMATE = LeadEstimate(math.nan, math.nan, math.nan, math.inf, 0)
"""What :meth:`LeadEstimator.step` returns before a track exists."""


class LeadEstimator:
    """The Kalman filter of one radar's target (module docstring); plain floats, no arrays
    (it runs at every controller sample)."""

    def __init__(
        self,
        range_noise_std_m: float,
        range_rate_noise_std_mps: float,
        jerk_psd_m2ps5: float = DEFAULT_JERK_PSD_M2PS5,
        initial_accel_std_mps2: float = INITIAL_ACCEL_STD_MPS2,
        max_coast_s: float = MAX_COAST_S,
    ) -> None:
        self.range_var_m2 = check_positive("range_noise_std_m", range_noise_std_m) ** 2
        self.rate_var_m2ps2 = check_positive("range_rate_noise_std_mps", range_rate_noise_std_mps) ** 2
        self.jerk_psd_m2ps5 = check_nonnegative("jerk_psd_m2ps5", jerk_psd_m2ps5)
        self.initial_accel_var_m2ps4 = check_nonnegative("initial_accel_std_mps2", initial_accel_std_mps2) ** 2
        self.max_coast_s = check_nonnegative("max_coast_s", max_coast_s)
        self.reset()

    @classmethod
    def for_radar(cls, radar: RadarConfig | None, jerk_psd_m2ps5: float = DEFAULT_JERK_PSD_M2PS5) -> LeadEstimator:
        """The filter for ``radar``'s noise, each std no lower than its floor
        (:data:`RANGE_NOISE_FLOOR_M`, :data:`RANGE_RATE_NOISE_FLOOR_MPS`); None: an ideal radar."""
        range_std = radar.range_noise_std_m if radar is not None else 0.0
        rate_std = radar.range_rate_noise_std_mps if radar is not None else 0.0
        return cls(
            max(range_std, RANGE_NOISE_FLOOR_M),
            max(rate_std, RANGE_RATE_NOISE_FLOOR_MPS),
            jerk_psd_m2ps5=jerk_psd_m2ps5,
        )

    def reset(self) -> None:
        """Forget the track."""
        self.target_id = -1
        """The radar target the track follows (−1: none)."""
        self.x = [math.nan, math.nan, math.nan]
        """[R, v_p, a_p]."""
        self.p = [[0.0] * 3 for _ in range(3)]
        """P, the covariance of x."""
        self.time_s = math.nan
        """The instant x refers to."""
        self.last_measured_s = math.nan
        self.n_updates = 0
        self._ego_speed_mps = math.nan

    @property
    def estimate(self) -> LeadEstimate:
        """The current estimate (:data:`NO_ESTIMATE` without a track)."""
        if self.n_updates == 0:
            return NO_ESTIMATE
        x = self.x
        return LeadEstimate(x[0], x[1], x[2], self.p[2][2], self.n_updates)

    def step(
        self,
        time_s: float,
        target_id: int,
        range_m: float,
        lead_speed_mps: float,
        ego_speed_mps: float = math.nan,
    ) -> LeadEstimate:
        """Advance the track to ``time_s`` and apply this sample's reading.

        ``lead_speed_mps`` is v + Ṙ (NaN: a dropout, prediction only); ``range_m`` the
        measured R (NaN: none, the speed row alone); ``ego_speed_mps`` the INS speed, which
        moves the predicted gap (NaN: the gap is not tracked)."""
        measured = lead_speed_mps == lead_speed_mps
        if measured and (
            target_id != self.target_id
            or self.n_updates == 0
            or time_s - self.last_measured_s > self.max_coast_s + 1e-9
        ):
            self._start(time_s, target_id, range_m, lead_speed_mps, ego_speed_mps)
            return self.estimate
        if self.n_updates == 0:
            return NO_ESTIMATE
        self._predict(time_s, ego_speed_mps)
        if measured:
            if range_m == range_m:
                if self.x[0] != self.x[0]:  # the gap was not tracked: start it from this reading
                    self._start_gap(range_m)
                else:
                    self._update_row(0, range_m, self.range_var_m2)
            self._update_row(1, lead_speed_mps, self.rate_var_m2ps2)
            self.n_updates += 1
            self.last_measured_s = time_s
        return self.estimate

    def _start(self, time_s: float, target_id: int, range_m: float, speed_mps: float, ego_speed_mps: float) -> None:
        self.target_id = target_id
        self.x = [range_m, speed_mps, 0.0]
        p = self.p
        for row in p:
            row[0] = row[1] = row[2] = 0.0
        p[0][0] = self.range_var_m2 if range_m == range_m else 0.0
        p[1][1], p[2][2] = self.rate_var_m2ps2, self.initial_accel_var_m2ps4
        self.time_s = self.last_measured_s = time_s
        self.n_updates = 1
        self._ego_speed_mps = ego_speed_mps

    def _start_gap(self, range_m: float) -> None:
        p = self.p
        self.x[0] = range_m
        p[0][1] = p[1][0] = p[0][2] = p[2][0] = 0.0
        p[0][0] = self.range_var_m2

    def _predict(self, time_s: float, ego_speed_mps: float) -> None:
        """x ← F x − [Δs_e, 0, 0], P ← F P Fᵀ + Q over T = ``time_s`` − the track's time."""
        t = time_s - self.time_s
        self.time_s = time_s
        ego_before, self._ego_speed_mps = self._ego_speed_mps, ego_speed_mps
        if t <= 0.0:
            return
        x, p, q = self.x, self.p, self.jerk_psd_m2ps5
        half_t2 = 0.5 * t * t
        x[0] += t * x[1] + half_t2 * x[2] - 0.5 * t * (ego_before + ego_speed_mps)  # NaN without ego speed
        x[1] += t * x[2]
        # F P: row i of F times P
        fp = [[p[0][j] + t * p[1][j] + half_t2 * p[2][j] for j in range(3)]]
        fp.append([p[1][j] + t * p[2][j] for j in range(3)])
        fp.append(list(p[2]))
        t2, t3 = t * t, t * t * t
        qm = (
            (q * t3 * t2 / 20.0, q * t2 * t2 / 8.0, q * t3 / 6.0),
            (q * t2 * t2 / 8.0, q * t3 / 3.0, q * t2 / 2.0),
            (q * t3 / 6.0, q * t2 / 2.0, q * t),
        )
        for i in range(3):
            row = fp[i]
            p[i][0] = row[0] + t * row[1] + half_t2 * row[2] + qm[i][0]
            p[i][1] = row[1] + t * row[2] + qm[i][1]
            p[i][2] = row[2] + qm[i][2]
        if x[0] != x[0]:  # no gap tracked: keep its row and column out of the numbers
            p[0][0] = p[0][1] = p[1][0] = p[0][2] = p[2][0] = 0.0

    def _update_row(self, i: int, z: float, var: float) -> None:
        """The scalar update of measurement row i (module docstring)."""
        x, p = self.x, self.p
        s = p[i][i] + var
        k = [p[0][i] / s, p[1][i] / s, p[2][i] / s]
        y = z - x[i]
        pi = list(p[i])
        for r in range(3):
            x[r] += k[r] * y
            row = p[r]
            for c in range(3):
                row[c] -= k[r] * pi[c]
