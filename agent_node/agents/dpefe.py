"""DP-T: dynamic programming in expected free energy (DPEFE; paper, Methods "DPEFE").

Backward recursion over T look-ahead steps for EVERY joint state at once (model.dpefe_plan):

    G_{T-1}(u|s) = D_KL[Q(o'|u, s) || C]
    Q_t(u|s)     = sigma(-plan_precision * G_t(u|s))
    G_t(u|s)     = D_KL[Q(o'|u, s) || C] + E_{Q(s'|s,u) Q_{t+1}(u'|s')} [G_{t+1}(u'|s')]

then u ~ sigma(ln E - precision * G_0(. | s_now)). T = 1 is one-step planning (G_0 = the one-step risk).
The risk is summed over modalities once per step and the future term is taken once over the JOINT next
state, so nothing is counted three times (docs/authors_code.md, defect 5). The expectation B_u^T v uses the
factorised B: the sparse ball counts (model.BallExpectation) then (8 x 8) per action, never a dense
2432 x 2432 x 3 tensor (model.dpefe_plan_factorised).

Re-planning cadence (`replan`): the plan is recomputed before an act when it is stale:
    'change'   (default) whenever B or C changed since the last plan. B learns every tick, so in practice
               this re-plans every rally tick on the current observation (never on a stale one).
    'outcome'  when C changed (after every hit and miss) and at the first act of every rally; B keeps
               learning in between and enters the next plan. Much cheaper; at least once per rally.
    N (int)    at most every N ticks, if the model changed (and always at a rally's first act).
"""
from __future__ import annotations

import time

import numpy as np

from agent_node.agents.model import OneStepRisk, dpefe_plan_factorised, risk_all_states, softmax3
from agent_node.agents.model_agent import ModelBasedAgent
from agent_node.agents.params import as_float, as_int
from agent_node.decoding import Outcome


class DpAgent(ModelBasedAgent):
    """Parameters: horizon T (default 2), precision (default 1.0), plan_precision (the softmax inside the
    recursion, default 1.0 = eq. actdist as written), replan ('change' | 'outcome' | N), plus the model
    parameters of AifAgent (b_prior, pref, pref_rate, pref_window)."""

    name = "dp"

    def __init__(self, horizon: int = 2, plan_precision: float = 1.0, replan: str = "change", **model) -> None:
        self.horizon = as_int("horizon", horizon, lo=1)
        self.plan_precision = as_float("plan_precision", plan_precision, lo=0.0)
        if str(replan) in ("change", "outcome"):
            self.replan = str(replan)
        else:
            try:
                self.replan = as_int("replan", replan, lo=1)
            except ValueError:
                raise ValueError(f"replan must be 'change', 'outcome' or an integer >= 1, got {replan!r}") from None
        super().__init__(**model)

    def _init_model(self) -> None:
        super()._init_model()
        self.G = None  # (3, 2432) EFE of the current plan
        self._planned_at = None  # (B.version, C.version) of the current plan
        self._ticks_since_plan = 0
        self._new_rally = True
        self.plans = 0
        # caches between plans: for per-modality C, the running sums that give the risk of all state-actions in
        # O(304 + 24); for joint C, the dense normalised ball factor (only rows that learned are refreshed)
        self._Bb = None
        self._Bb_version = 0
        self._Bb_owner = None
        self._dirty_rows = set()
        self._notified = 0  # transitions this agent was told about since the cache was refreshed
        self._risk = OneStepRisk(self.B, self.prefs) if self.pref == "modality" else None

    def on_transition(self, s: int, u: int, s_next: int) -> None:
        if self._risk is not None:
            self._risk.on_update(s, u, s_next)
        else:  # joint C keeps the dense ball factor (_ball_matrix)
            self._dirty_rows.add(s // 8)
            self._notified += 1

    def plan(self) -> None:
        t0 = time.perf_counter()
        if self._risk is not None:
            if self._risk.B is not self.B or self._risk.prefs is not self.prefs:
                self._risk = OneStepRisk(self.B, self.prefs)  # the model objects were replaced
            K = self._risk.all_states()
        else:  # joint C: the risk needs the dense ball factor
            K = risk_all_states(self.B, self.prefs, self._ball_matrix(), self.B.paddle_matrix())
        self.G = dpefe_plan_factorised(K, self.B, self.horizon, self.plan_precision)
        self._planned_at = (self.B.version, self.prefs.version)
        self._ticks_since_plan = 0
        self.plans += 1
        self._plan_ms = (time.perf_counter() - t0) * 1e3

    def _ball_matrix(self) -> np.ndarray:
        """The dense (304 x 304) ball factor, refreshing only the rows that learned since the last call."""
        if self._Bb is None or self._Bb_owner is not self.B or self.B.version - self._Bb_version != self._notified:
            self._Bb = self.B.ball_matrix()  # first plan, or B was changed behind the agent's back
        elif self._dirty_rows:
            self.B.ball_matrix(out=self._Bb, rows=self._dirty_rows)
        self._dirty_rows.clear()
        self._notified = 0
        self._Bb_version = self.B.version
        self._Bb_owner = self.B
        return self._Bb

    def _stale(self) -> bool:
        if self.G is None or self._new_rally:
            return True
        versions = (self.B.version, self.prefs.version)
        if self.replan == "change":
            return versions != self._planned_at
        if self.replan == "outcome":
            return versions[1] != self._planned_at[1]
        return self._ticks_since_plan >= self.replan and versions != self._planned_at

    def action_probabilities(self, s: int) -> np.ndarray:
        if self._stale():
            self.plan()
        self._new_rally = False
        self._ticks_since_plan += 1
        return softmax3(self.G[:, s].tolist(), self.precision, self.log_E)

    def on_outcome(self, outcome: str) -> None:
        if outcome == Outcome.MISS:
            self._new_rally = True
