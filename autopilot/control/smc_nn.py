"""SMC with NN-tuned sliding surfaces (thesis section 3.4): the thesis's SMC-NN.

Identical to :mod:`autopilot.control.smc` except that the position-loop slopes
alpha_x, alpha_y, alpha_z are adapted online by :class:`autopilot.control.nn.AlphaAdaptation`
(eq. 3.20-3.25). The network's input H = alpha e + e' (eq. 3.20) is the sliding variable
s of eq. 3.3; the activation f(H) enters only through the gradient f'(H), and the control
law keeps the reaching term beta tanh(s) of eq. 3.6/3.13 (see docs/controllers.md).
The attitude loop is the thesis's fixed-gain SMC (Fig. 4.11 adapts only the position
controllers).
"""

from __future__ import annotations

from autopilot.config import QuadConfig
from autopilot.control.base import Cascade
from autopilot.control.nn import AlphaAdaptation
from autopilot.control.smc import SmcAttitudeController, SmcPositionController


class SmcNnPositionController(SmcPositionController):
    """SMC position loop whose alphas follow the online NN update (eq. 3.20-3.25).

    Parameters
    ----------
    config : QuadConfig
        As :class:`SmcPositionController`, plus ``nn`` (gamma, activation, a, bounds, rule).
    """

    adaptive = True

    def __init__(self, config: QuadConfig):
        self.adaptation = AlphaAdaptation(config.nn)
        super().__init__(config)

    def _adapt(self, dt_s: float, e: tuple[float, float, float], s: tuple[float, ...]) -> None:
        # H = alpha e + e' (eq. 3.20) is the sliding variable s computed by the caller.
        self.adaptation.step(self.alpha, e, s, dt_s)  # eq. 3.23-3.25


def build_smc_nn(config: QuadConfig) -> Cascade:
    """The thesis SMC-NN as a :class:`Cascade` (adaptive position loop, SMC attitude loop)."""
    return Cascade("smc-nn", SmcNnPositionController(config), SmcAttitudeController(config))
