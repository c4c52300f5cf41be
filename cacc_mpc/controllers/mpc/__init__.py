"""Model predictive CACC: μ-dependent acceleration and jerk limits, delayed V2V previews.

:class:`MPCConfig` (registered as ``"mpc"``) describes it; ``config.build(context)`` gives
an :class:`MPCController` with the protocol's ``step``. The QP (:mod:`.condensed`) on the
prediction model (:mod:`.model`) is built once per run, solved by DAQP, OSQP, any qpsolvers
backend or the CasADi formulation (:mod:`.solvers`).
"""

from .config import MPCConfig, implement_with
from .controller import MPCController
from .linear import SampledStringResponse

# MPCConfig builds these two without importing them: they read the config, so they sit above it
implement_with(controller=MPCController, string_response=SampledStringResponse)

__all__ = ["MPCConfig", "MPCController"]
