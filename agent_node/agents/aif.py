"""AIF-1: classical active inference with one-step planning (paper, Methods "AIF").

    G(u) = sum over ALL modalities m of  D_KL[Q(o_m' | s, u) || C_m]  +  E_Q H[A_m]      (eq. EFE_CAI, T = 1)
    Q(u) = sigma(ln E - precision * G(u)),   u ~ Q(u)

Only the current state's predicted next-state distribution is needed (one row of the factorised B), so a
step costs O(304 + 3 x 8). The expected ambiguity is exactly 0 because A is the identity (each state
produces one outcome with certainty); it is kept in the formula and computed generically in
model.expected_free_energy, which the tests check against this fast path. The authors' code kept only the
last modality's term (docs/authors_code.md, defect 1); here the terms are summed.
"""
from __future__ import annotations

import numpy as np

from agent_node.agents.model import OneStepRisk, risk_at_state, softmax3
from agent_node.agents.model_agent import ModelBasedAgent


class AifAgent(ModelBasedAgent):
    """Parameters (all key=value from the CLI):
        precision    action precision in sigma(-precision G) (default 1.0: the paper's equation as written)
        b_prior      total Dirichlet concentration of each B column's uniform prior (default 1.0)
        pref         'modality' (default, as the paper) or 'joint' (one C over 2432 states)
        pref_rate    step of the log-preference per windowed state and outcome (default 1.0)
        pref_window  ticks before an outcome whose states are credited (default 8)
    """

    name = "aif"

    def _init_model(self) -> None:
        super()._init_model()
        # the O(1) per-step path for per-modality C; the joint C uses the vectorised row (304 x 8)
        self._risk = OneStepRisk(self.B, self.prefs) if self.pref == "modality" else None

    def on_transition(self, s: int, u: int, s_next: int) -> None:
        if self._risk is not None:
            self._risk.on_update(s, u, s_next)

    def expected_free_energy(self, s: int) -> np.ndarray:
        ambiguity = 0.0  # E_{Q(s'|u)} H[P(o|s')] = 0 for A = identity (model.expected_ambiguity)
        risk = self._risk(s) if self._risk is not None else risk_at_state(self.B, self.prefs, s).tolist()
        return np.array(risk) + ambiguity

    def action_probabilities(self, s: int) -> np.ndarray:
        ambiguity = 0.0  # as above
        risk = self._risk(s) if self._risk is not None else risk_at_state(self.B, self.prefs, s).tolist()
        return softmax3([r + ambiguity for r in risk], self.precision, self.log_E)
