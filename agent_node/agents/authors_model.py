"""AIF-1 and DP-T with the authors' choices as switches (rig_interfaces/profile.py; docs/fidelity.md).

From github.com/aswinpaul/pong_ai_2023 @ e276551:

    efe_modalities  all | last: the one-step agent keeps only the last modality's EFE (main/pymdp/agent_si.py:
                    130-136). In the authors' model the action is attached to the ball-x factor and the
                    paddle-y factor has a single control, so that term, KL[A_p B_p q || C_p] + ambiguity, is
                    the same for every action and softmax(-precision G) is uniform whatever the precision:
                    AIF-1 plays at random while it learns (docs/authors_code.md, defects 1 and 2).
    c_sign          rig | flipped: C is learned with the reward's sign reversed (trial_dpefe.py:156-161): the
                    states before a hit are credited as if before a miss, and the other way round.
    dp_plan         rig | episode: DP plans at a rally's first act only (agent_dpefe_z_learning.py:92-124)
                    and acts on that plan for the whole rally; with `first_observation=stale` that first act
                    sees the state of the rally before.
    dp_horizon      steps | paper: applied in the configuration (rig_interfaces.config), not here: the
                    paper's DP-T looks T-1 steps ahead, i.e. this rig's horizon T-1.
    dp_risk         once | per-modality: registered, not implemented (docs/fidelity.md).
With every switch at its default these classes are AifAgent and DpAgent unchanged.
"""
from __future__ import annotations

import numpy as np

from agent_node.agents.aif import AifAgent
from agent_node.agents.dpefe import DpAgent
from agent_node.agents.params import as_choice
from agent_node.decoding import Outcome

_FLIP = {Outcome.HIT: Outcome.MISS, Outcome.MISS: Outcome.HIT}


def _learn_flipped(agent, outcome: str) -> None:
    """ModelBasedAgent.learn with C credited under the opposite outcome; everything else as the outcome says."""
    agent.prefs.update(list(agent._window), _FLIP[Outcome(outcome)])
    agent._window.clear()
    if outcome == Outcome.MISS:
        agent._prev = None
    agent.on_outcome(outcome)


class AuthorsAifAgent(AifAgent):
    def __init__(self, efe_modalities: str = "all", c_sign: str = "rig", **model) -> None:
        self.efe_last = as_choice("efe_modalities", efe_modalities, ("all", "last")) == "last"
        self.c_flipped = as_choice("c_sign", c_sign, ("rig", "flipped")) == "flipped"
        super().__init__(**model)

    def action_probabilities(self, s: int) -> np.ndarray:
        if self.efe_last:  # G(u) equal for all u in the authors' model: softmax(ln E - precision G) = E
            return self.E
        return super().action_probabilities(s)

    def learn(self, outcome: str) -> None:
        if self.c_flipped:
            _learn_flipped(self, outcome)
        else:
            super().learn(outcome)


class AuthorsDpAgent(DpAgent):
    def __init__(self, dp_plan: str = "rig", c_sign: str = "rig", **dp) -> None:
        self.plan_per_rally = as_choice("dp_plan", dp_plan, ("rig", "episode")) == "episode"
        self.c_flipped = as_choice("c_sign", c_sign, ("rig", "flipped")) == "flipped"
        super().__init__(**dp)

    def _stale(self) -> bool:
        if self.plan_per_rally:
            return self.G is None or self._new_rally
        return super()._stale()

    def learn(self, outcome: str) -> None:
        if self.c_flipped:
            _learn_flipped(self, outcome)
        else:
            super().learn(outcome)
