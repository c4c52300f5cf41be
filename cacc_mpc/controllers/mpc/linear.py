"""The MPC as a linear law while no constraint is active, and its string frequency response.

Without active constraints the condensed QP's minimiser is U* = −H_UU⁻¹ f_U with f_U linear
in the state, the preview and the previous command (:mod:`.model`), so its first input is

.. math::
    u_k = K_x x_k + K_u u_{k-1} + K_p\\, a_p(t_k - \\theta),
    \\qquad K_p = \\sum_{j} K_{d,j}\\, w_j

where the preview is the predecessor's acceleration received with delay θ and extended over
the horizon by the extrapolation (w_j = 1 for ``"hold"``, w_j = exp(−(θ + j T_s)/τ_a) for
``"decay"``). K_x acts on [e, Δv, v, a]; its v entry is zero (the cost sees v only through
e), so the loop is analysed on ξ = [e, Δv, a, u_{−1}].

**Sampled-data string response.** The predecessor's acceleration a_p(t) = â e^{jωt} acts on
the continuous plant; over one sample its effect is exactly
E(ω) = ∫₀^{T_s} e^{A_c(T_s−σ)} E_c e^{jωσ} dσ = (jωI − A_c)⁻¹(e^{jωT_s} I − e^{A_c T_s}) E_c.
In steady state ξ_k = Ξ z^k, z = e^{jωT_s}:

.. math::
    (zI - M)\\,\\Xi = N(\\omega)\\,\\hat a, \\quad
    M = \\begin{bmatrix} A + B K_x & B K_u \\\\ K_x & K_u \\end{bmatrix}, \\quad
    N = \\begin{bmatrix} E(\\omega) + B K_p e^{-j\\omega\\theta} \\\\ K_p e^{-j\\omega\\theta} \\end{bmatrix}

The command u_k = U z^k, held, has the fundamental U (1 − e^{−jωT_s})/(jωT_s), and the
follower's acceleration is that through the lag, so

.. math::
    \\Gamma(j\\omega) = \\frac{U}{\\hat a}\\,\\frac{1 - e^{-j\\omega T_s}}{j\\omega T_s}\\,
    \\frac{1}{1 + j\\omega\\tau}, \\qquad U = K_x \\Xi_x + K_u \\Xi_u + K_p e^{-j\\omega\\theta}\\hat a

It is exact for a sinusoidal predecessor (the imposed leader); behind a sampled predecessor
its higher harmonics are neglected.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ...freqresp import peak_gain_of
from .condensed import CondensedQP
from .config import MPCConfig, build_qp
from .model import A_, DV_, E_, continuous_model

_REDUCED = [E_, DV_, A_]


@dataclass(frozen=True)
class LinearMPCLaw:
    """u = K_x x + K_u u_{−1} + K_d · preview, the MPC without active constraints."""

    state_gain: np.ndarray
    """K_x on [e, Δv, v, a]."""
    previous_cmd_gain: float
    preview_gain: np.ndarray
    """K_d, one entry per preview sample."""


def law_of(qp: CondensedQP) -> LinearMPCLaw:
    """The unconstrained first-input law of the QP ``qp``."""
    state_gain, previous_cmd_gain, preview_gain = qp.unconstrained_first_input_gains()
    return LinearMPCLaw(state_gain=state_gain, previous_cmd_gain=previous_cmd_gain, preview_gain=preview_gain)


def linear_law(config: MPCConfig, lag_s: float) -> LinearMPCLaw:
    """The unconstrained first-input law of ``config`` for a vehicle with lag ``lag_s``."""
    return law_of(build_qp(config, lag_s))


def preview_weights(config: MPCConfig, delay_s: float) -> np.ndarray:
    """w_j of the extrapolation of a message of age θ = ``delay_s`` (module docstring)."""
    j = np.arange(config.horizon)
    if config.preview_extrapolation == "hold":
        return np.ones(config.horizon)
    return np.exp(-(delay_s + j * config.sample_period_s) / config.preview_decay_s)


@dataclass(frozen=True)
class SampledStringResponse:
    """Γ(jω) of the sampled MPC loop (module docstring); same interface as
    :class:`cacc_mpc.freqresp.StringTransferFunction` where the stability analysis needs it."""

    config: MPCConfig
    lag_s: float
    """τ of the plant; the controller's gains use the model's lag (``MPCConfig.model_lag_s``,
    this one when None), so a mismatch between the two is analysed too."""
    delay_s: float
    controller_name: str = "mpc"

    @functools.cached_property
    def _loop(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        law = linear_law(self.config, self.lag_s)
        qp_step = self.config.sample_period_s
        ac, bc, _ = continuous_model(self.config.time_gap_s, self.lag_s)
        import scipy.linalg  # imported where used: 0.4 s of import that `import cacc_mpc` need not pay

        ad = scipy.linalg.expm(ac * qp_step)
        aug = np.zeros((5, 5))
        aug[:4, :4], aug[:4, 4] = ac, bc
        bd = scipy.linalg.expm(aug * qp_step)[:4, 4]
        kx = law.state_gain
        kp = float(law.preview_gain @ preview_weights(self.config, self.delay_s))
        r = _REDUCED
        m = np.zeros((4, 4))
        m[:3, :3] = ad[np.ix_(r, r)] + np.outer(bd[r], kx[r])
        m[:3, 3] = bd[r] * law.previous_cmd_gain
        m[3, :3] = kx[r]
        m[3, 3] = law.previous_cmd_gain
        return m, bd[r], kx[r], law.previous_cmd_gain, kp

    def closed_loop_matrix(self) -> np.ndarray:
        """M of ξ_{k+1} = M ξ_k, ξ = [e, Δv, a, u₋₁] (module docstring): the sampled loop of
        the unconstrained law without the preview; its eigenvalues are the nominal poles."""
        return self._loop[0].copy()

    def is_internally_stable(self) -> bool:
        """True when the sampled loop's eigenvalues lie inside the unit circle."""
        m = self._loop[0]
        return bool(np.max(np.abs(np.linalg.eigvals(m))) < 1.0 - 1e-9)

    def frequency_response(self, omega_rps: np.ndarray | float) -> np.ndarray:
        """Complex Γ(jω) at ``omega_rps`` [rad/s] (same shape; Γ(0) = 1)."""
        omega = np.asarray(omega_rps, dtype=float)
        flat = omega.reshape(-1)
        m, bd, kx, ku, kp = self._loop
        ts, tau, theta = self.config.sample_period_s, self.lag_s, self.delay_s
        ac, _, ec = continuous_model(self.config.time_gap_s, tau)
        w = np.where(flat == 0.0, 1.0, flat)  # Γ(0) = 1 is set below
        jw = 1j * w[:, None, None]
        eye = np.eye(4)
        # E(ω) = (jωI − A_c)⁻¹ (e^{jωT} I − e^{A_c T}) E_c, the closed form of the integral
        import scipy.linalg

        exp_a = scipy.linalg.expm(ac * ts)
        rhs_e = (np.exp(1j * w * ts)[:, None, None] * eye - exp_a) @ ec
        e_w = np.linalg.solve(jw * eye - ac, rhs_e[..., None])[..., 0][:, _REDUCED]
        delay = np.exp(-1j * w * theta)
        rhs = np.concatenate([e_w + np.outer(delay * kp, bd), (kp * delay)[:, None]], axis=1)
        z = np.exp(1j * w * ts)[:, None, None]
        xi = np.linalg.solve(z * np.eye(4) - m, rhs[..., None])[..., 0]
        u = xi[:, :3] @ kx + ku * xi[:, 3] + kp * delay
        hold = (1.0 - np.exp(-1j * w * ts)) / (1j * w * ts)
        out = u * hold / (1.0 + 1j * w * tau)
        out[flat == 0.0] = 1.0
        return out.reshape(omega.shape)

    def magnitude(self, omega_rps: np.ndarray | float) -> np.ndarray:
        return np.abs(self.frequency_response(omega_rps))

    def dc_gain(self) -> float:
        return 1.0

    def peak_gain(self) -> float:
        """sup of |Γ(jω)| up to the Nyquist frequency; ``math.inf`` if the loop is unstable."""
        return peak_gain_of(self, self.nyquist_rps())

    def nyquist_rps(self) -> float:
        """π/T_s: the response is defined up to the sampling's Nyquist frequency."""
        return math.pi / self.config.sample_period_s
