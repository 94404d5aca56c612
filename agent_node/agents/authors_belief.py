"""The state belief of the authors' CFL agent: pymdp's VANILLA inference on their generative model.

Switch `belief=authors` (rig_interfaces/profile.py). Transcribed from github.com/aswinpaul/pong_ai_2023 @
e276551 (main/pong_trials/trial_clmethod.py:71-91,118; main/pymdp/agent_cl.py:103-159; main/pymdp/agent.py:
397-462,661-689; main/pymdp/algos/fpi.py:10-142; main/pymdp/learning.py:9-104; main/pymdp/maths.py:263-267,
359-373), written afresh and vectorised, never importing that code:

  * three hidden factors, ball-x (38), ball-y (8), paddle-y (8), and three modalities, each the identity of
    one factor: A[m] = I + 1e-16 everywhere else, A learned with rate 1 (pA <- pA + o_m (x) qs) from the
    posterior, not from the observed state;
  * B per factor, every entry 1e-16 then normalised (uniform columns), learned with rate 1e16 from
    (qs, qs_prev); the three actions are attached to the BALL-X factor, ball-y and paddle-y have one control,
    so nothing in the model says that the action moves the paddle (docs/authors_code.md, defect 2);
  * each step: prior_f = B_f[:, :, u_f] qs_prev_f (the uniform D before the first action), then at most 10
    Jacobi fixed-point sweeps q_f = softmax(E_{q_-f}[ln(L + 1e-16)] + ln(prior_f + 1e-16)), stopped when the
    free energy moves by less than 1e-3;
  * the first act of a rally infers without learning (agent_cl.py:103-129), the others learn B, then A.
The belief the agent acts on is the Kronecker product of the three marginals (2432, ball-x major).

Why it matters (issue 11): because ln(L + 1e-16) of a wrong state is about -36.8 and ln(prior + 1e-16) of a
never-seen transition about -36.8 too, a transition seen for the first time loses to the one B predicts and
the posterior puts its mass on a state the game is not in; CFL then acts and learns in that state.
"""
from __future__ import annotations

from typing import List, Optional, Sequence

import numpy as np

EPS = 1e-16
N_FACTOR_STATES = (38, 8, 8)
N_CONTROLS = (3, 1, 1)
LR_B = 1e16  # trial_clmethod.py:118
LR_A = 1.0  # pymdp default, agent.py:58
FPI_ITER, FPI_DF_TOL = 10, 0.001  # agent.py:743-747


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max())
    return e / e.sum()


class AuthorsBelief:
    """The posterior marginals qs of the authors' model, updated one observation at a time."""

    def __init__(self) -> None:
        ns = N_FACTOR_STATES
        self.pA: List[np.ndarray] = []
        for m, n in enumerate(ns):
            a = np.full((n,) + ns, EPS)
            idx = [slice(None)] * 4
            for k in range(n):
                idx[0], idx[1 + m] = k, k
                a[tuple(idx)] = 1.0
            self.pA.append(a)
        # pA = A at the start (agent_cl.py:30-31), already normalised up to 1e-16; keep the column sums
        self.colsum = [a.sum(axis=0) for a in self.pA]
        self.pB = [np.full((n, n, c), 1.0 / n) for n, c in zip(ns, N_CONTROLS)]  # 1e-16 normalised
        self.qs: List[np.ndarray] = [np.full(n, 1.0 / n) for n in ns]
        self.action: Optional[Sequence[int]] = None

    # --------------------------------------------------------------------------- inference
    def likelihood(self, obs: Sequence[int]) -> np.ndarray:
        """prod_m A[m][o_m] over the joint (38, 8, 8), A = pA / column sums."""
        L = np.ones(N_FACTOR_STATES)
        for m, o in enumerate(obs):
            L *= self.pA[m][o] / self.colsum[m]
        return L

    def prior(self) -> List[np.ndarray]:
        if self.action is None:
            return [np.full(n, 1.0 / n) for n in N_FACTOR_STATES]  # D, uniform
        out = []
        for f, (pb, q) in enumerate(zip(self.pB, self.qs)):
            b = pb[:, :, int(self.action[f])]
            out.append((b / b.sum(axis=0, keepdims=True)) @ q)
        return out

    def infer(self, obs: Sequence[int]) -> List[np.ndarray]:
        log_l = np.log(self.likelihood(obs) + EPS)
        log_p = [np.log(p + EPS) for p in self.prior()]
        qs = [np.full(n, 1.0 / n) for n in N_FACTOR_STATES]
        prev = _free_energy(qs, log_p)
        it, dF = 0, 1.0
        with np.errstate(divide="ignore", invalid="ignore", under="ignore"):
            while it < FPI_ITER and dF >= FPI_DF_TOL:
                q_all = qs[0][:, None, None] * qs[1][None, :, None] * qs[2][None, None, :]
                LL = log_l * q_all
                marg = (LL.sum(axis=(1, 2)), LL.sum(axis=(0, 2)), LL.sum(axis=(0, 1)))
                qs = [_softmax(marg[f] / qs[f] + log_p[f]) for f in range(3)]  # Jacobi: old q in the divisor
                vfe = _free_energy(qs, log_p, log_l)
                dF, prev = abs(prev - vfe), vfe
                it += 1
        self.qs = qs
        return qs

    # --------------------------------------------------------------------------- learning
    def learn(self, obs: Sequence[int], qs_prev: List[np.ndarray]) -> None:
        """update_B(qs_prev) then update_A(obs) (agent_cl.py:143-147), with the current qs and action."""
        for f in range(3):
            u = int(self.action[f])
            self.pB[f][:, :, u] += LR_B * np.outer(self.qs[f], qs_prev[f])  # B > 0 everywhere: no mask
        q_all = self.qs[0][:, None, None] * self.qs[1][None, :, None] * self.qs[2][None, None, :]
        for m, o in enumerate(obs):
            self.pA[m][o] += LR_A * q_all
            self.colsum[m] += LR_A * q_all

    def joint(self) -> np.ndarray:
        """The Kronecker product of the marginals (2432), ball-x major, paddle-y minor."""
        return np.kron(np.kron(self.qs[0], self.qs[1]), self.qs[2])


def _free_energy(qs, log_p, log_l=None) -> float:
    """maths.py:359-373: sum_f q_f . ln(q_f + 1e-16) - q_f . ln prior_f, minus the accuracy E_q[ln L]."""
    F = 0.0
    for q, lp in zip(qs, log_p):
        F += float(q @ np.log(q + EPS)) - float(q @ lp)
    if log_l is not None:
        q_all = qs[0][:, None, None] * qs[1][None, :, None] * qs[2][None, None, :]
        F -= float(np.sum(log_l * q_all))
    return F
