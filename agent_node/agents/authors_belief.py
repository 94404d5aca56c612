"""The state belief of the authors' CFL agent: pymdp's VANILLA inference on their generative model.

Switch `belief=authors` (rig_interfaces/profile.py). Transcribed from github.com/aswinpaul/pong_ai_2023 @
e276551 (main/pong_trials/trial_clmethod.py:71-91,118; main/pymdp/agent_cl.py:103-159; main/pymdp/agent.py:
397-462,661-689; main/pymdp/algos/fpi.py:10-142; main/pymdp/learning.py:9-104; main/pymdp/maths.py:263-267,
359-373), written afresh and vectorised, never importing that code:

  * three hidden factors, ball-x (38), ball-y (8), paddle-y (8), and three modalities, each the identity of
    one factor. The trial script fills A with 1e-16 and then assigns an identity to EVERY slice
    (trial_clmethod.py:72-84), which overwrites the 1e-16s: A is exactly the identity, and since pymdp learns
    A only where A > 0 (learning.py:55) and a column's diagonal alone normalises to 1, learning A (rate 1)
    never changes it. So the joint likelihood is 1 at the observed state and 0 elsewhere, and
    ln(L + 1e-16) is 0 there and ln(1e-16) = -36.84 everywhere else;
  * B per factor, every entry 1e-16 then normalised (uniform columns), learned with rate 1e16 from
    (qs, qs_prev); the three actions are attached to the BALL-X factor, ball-y and paddle-y have one control,
    so nothing in the model says that the action moves the paddle (docs/authors_code.md, defect 2);
  * each step: prior_f = B_f[:, :, u_f] qs_prev_f (the uniform D before the first action), then at most 10
    Jacobi fixed-point sweeps q_f = softmax(E_{q_-f}[ln(L + 1e-16)] + ln(prior_f + 1e-16)), stopped when the
    free energy moves by less than 1e-3;
  * the first act of a rally infers without learning (agent_cl.py:103-129), the others learn B, then A.
The belief the agent acts on is the Kronecker product of the three marginals (2432, ball-x major).

Why it matters (issue 11): the mean-field sweep sees the likelihood only through E_{q_-f}[ln(L + 1e-16)],
which from a spread q differs between a factor's levels by a fraction of 36.84 nats, while a never-seen
transition has ln(prior + 1e-16) = -36.8 against 0 for the one B predicts (B learned at rate 1e16 is almost
deterministic after one visit). Within 10 sweeps the posterior then often stays on the predicted state, or
spread, and CFL acts and learns on it.
"""
from __future__ import annotations

from typing import List, Optional, Sequence

import numpy as np

EPS = 1e-16
LOG_EPS = float(np.log(EPS))  # ln(0 + 1e-16): a state the observation rules out
N_FACTOR_STATES = (38, 8, 8)
N_CONTROLS = (3, 1, 1)
LR_B = 1e16  # trial_clmethod.py:118
FPI_ITER, FPI_DF_TOL = 10, 0.001  # agent.py:743-747


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max())
    return e / e.sum()


class AuthorsBelief:
    """The posterior marginals qs of the authors' model, updated one observation at a time."""

    def __init__(self) -> None:
        ns = N_FACTOR_STATES
        self.pB = [np.full((n, n, c), 1.0 / n) for n, c in zip(ns, N_CONTROLS)]  # 1e-16 normalised
        self.colsum = [pb.sum(axis=0) for pb in self.pB]  # (n, c): B = pB / colsum, kept as pB grows
        self.qs: List[np.ndarray] = [np.full(n, 1.0 / n) for n in ns]
        self.action: Optional[Sequence[int]] = None

    # --------------------------------------------------------------------------- inference
    @staticmethod
    def likelihood(obs: Sequence[int]) -> np.ndarray:
        """prod_m A[m][o_m] over the joint (38, 8, 8) with A = identity: 1 at the observed state, 0 elsewhere."""
        L = np.zeros(N_FACTOR_STATES)
        L[tuple(int(o) for o in obs)] = 1.0
        return L

    def prior(self) -> List[np.ndarray]:
        if self.action is None:
            return [np.full(n, 1.0 / n) for n in N_FACTOR_STATES]  # D, uniform
        out = []
        for f, (pb, q) in enumerate(zip(self.pB, self.qs)):
            u = int(self.action[f])
            out.append(pb[:, :, u] @ (q / self.colsum[f][:, u]))  # B_u q, B_u = pB_u / its column sums
        return out

    def infer(self, obs: Sequence[int]) -> List[np.ndarray]:
        """The fixed-point sweeps of fpi.py:105-142, in closed form for this likelihood.

        ln(L + 1e-16) is 0 at the observed joint state o and ln(1e-16) everywhere else, so
            E_{q_-f}[ln(L + 1e-16)](k) = ln(1e-16) (1 - [k = o_f] prod_{g != f} q_g(o_g))
        and the accuracy E_q[ln(L + 1e-16)] = ln(1e-16) (1 - prod_g q_g(o_g)): the same numbers as pymdp's
        sum over the 2432-state tensor divided by q_f (agreement ~1e-13, tests/test_profile.py), in O(54)."""
        o = [int(x) for x in obs]
        log_p = [np.log(p + EPS) for p in self.prior()]
        qs = [np.full(n, 1.0 / n) for n in N_FACTOR_STATES]
        prev = _free_energy(qs, log_p)
        it, dF = 0, 1.0
        while it < FPI_ITER and dF >= FPI_DF_TOL:
            at = [q[of] for q, of in zip(qs, o)]
            new = []
            for f in range(3):
                others = at[(f + 1) % 3] * at[(f + 2) % 3]
                qL = np.full(N_FACTOR_STATES[f], LOG_EPS)
                qL[o[f]] = LOG_EPS * (1.0 - others)
                new.append(_softmax(qL + log_p[f]))  # Jacobi: every factor from the old q
            qs = new
            accuracy = LOG_EPS * (1.0 - qs[0][o[0]] * qs[1][o[1]] * qs[2][o[2]])
            vfe = _free_energy(qs, log_p) - accuracy
            dF, prev = abs(prev - vfe), vfe
            it += 1
        self.qs = qs
        return qs

    # --------------------------------------------------------------------------- learning
    def learn(self, obs: Sequence[int], qs_prev: List[np.ndarray]) -> None:
        """update_B(qs_prev) (agent_cl.py:143-145) with the current qs and the previous action; update_A
        (agent_cl.py:147) is a no-op on this A (see the module docstring)."""
        for f in range(3):
            u = int(self.action[f])
            self.pB[f][:, :, u] += LR_B * np.outer(self.qs[f], qs_prev[f])  # B > 0 everywhere: no mask
            self.colsum[f][:, u] += LR_B * qs_prev[f] * self.qs[f].sum()

    def joint(self) -> np.ndarray:
        """The Kronecker product of the marginals (2432), ball-x major, paddle-y minor."""
        q0, q1, q2 = self.qs
        return (q0[:, None, None] * q1[None, :, None] * q2[None, None, :]).ravel()


def _free_energy(qs, log_p) -> float:
    """maths.py:359-370: sum_f q_f . ln(q_f + 1e-16) - q_f . ln prior_f (the caller subtracts the accuracy)."""
    F = 0.0
    for q, lp in zip(qs, log_p):
        F += float(q @ np.log(q + EPS)) - float(q @ lp)
    return F
