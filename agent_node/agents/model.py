"""The experiment-informed generative model of the paper, and the maths the agents share.

Pure functions over numpy arrays, named after the quantity they compute (pymdp style), plus three small
stateful containers for the learned parameters (`FactorisedB`, `Preferences`) that keep their derived
quantities up to date incrementally, so an agent's per-step cost stays at a few tens of microseconds.

The model (paper, Methods "Experiment informed generative model"; docs/agents.md):

    states = observations (A = identity, fully observed): ball-x 38 x ball-y 8 x paddle-y 8 = 2432 joint
             states, joint index s = (ball_x * 8 + ball_y) * 8 + paddle_y  (agent_node.decoding.Observation)
    actions  0 = UP (+10 px thrust, towards +y), 1 = DOWN (-10), 2 = STAY  (pong_game_node.game.Action)
    B        learned transition dynamics, Dirichlet counts (FactorisedB)
    C        learned prior preferences (Preferences), per modality (default) or joint
    D, E     state and action priors: uniform

Conventions: a transition matrix B[u] is column-stochastic, B[u][s_next, s] = P(s_next | s, u); logs are
natural; 0 log 0 = 0.
"""
from __future__ import annotations

import math
from typing import Sequence, Tuple

import numpy as np

from agent_node.decoding import Outcome

N_BALL_X = 38
N_BALL_Y = 8
N_PADDLE_Y = 8
N_BALL = N_BALL_X * N_BALL_Y  # 304 ball states (ball-x major)
N_STATES = N_BALL * N_PADDLE_Y  # 2432
N_ACTIONS = 3  # UP, DOWN, STAY
MODALITIES = ("ball_x", "ball_y", "paddle_y")
MODALITY_SIZES = (N_BALL_X, N_BALL_Y, N_PADDLE_Y)

EPS = 1e-16  # guards log(0) where a distribution has exact zeros; never changes a non-zero probability


# ---------------------------------------------------------------------------------------------- basics
def softmax(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """sigma(x) along `axis`, numerically stable."""
    x = np.asarray(x, dtype=float)
    z = x - np.max(x, axis=axis, keepdims=True)
    e = np.exp(z)
    return e / np.sum(e, axis=axis, keepdims=True)


def log_softmax(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """ln sigma(x) = x - logsumexp(x), finite wherever x is."""
    x = np.asarray(x, dtype=float)
    z = x - np.max(x, axis=axis, keepdims=True)
    return z - np.log(np.sum(np.exp(z), axis=axis, keepdims=True))


def entropy(p: np.ndarray, axis: int = 0) -> np.ndarray:
    """Shannon entropy H(p) = -sum p ln p of the distribution(s) along `axis` (0 ln 0 = 0)."""
    p = np.asarray(p, dtype=float)
    return -np.sum(np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0), axis=axis)


def kl_divergence(p: np.ndarray, q: np.ndarray, axis: int = -1) -> np.ndarray:
    """D_KL[p || q] = sum p ln(p / q) along `axis` (terms with p = 0 contribute 0)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    safe_p = np.where(p > 0, p, 1.0)
    return np.sum(np.where(p > 0, p * (np.log(safe_p) - np.log(np.maximum(q, EPS))), 0.0), axis=axis)


def total_entropy(distributions: np.ndarray, axis: int = 0) -> float:
    """TE(Z) = sum over the distributions X of Z of H(X) (paper eq. "nme"). `axis` is the outcome axis: for a
    column-stochastic B (n_next, n_states) use axis=0; every other axis indexes distributions."""
    return float(np.sum(entropy(distributions, axis=axis)))


def nte(series: Sequence[float]) -> np.ndarray:
    """Normalised total entropy NTE = TE / max TE over the session (the paper's max-norm, sklearn
    normalize(norm='max') on a non-negative vector), as an array of the series' length.

    The maximum is taken over the finite values; a non-finite TE (NaN: not measured) gives NaN. One rule for
    the degenerate series: if no value is finite or the maximum is <= 0 (TE is an entropy, so 0 means every
    distribution is a point mass), TE / max TE is undefined and EVERY entry is NaN, never a guessed scale."""
    v = np.asarray(series, dtype=float)
    finite = np.isfinite(v)
    top = float(np.max(v[finite])) if finite.any() else math.nan
    if not top > 0:
        return np.full(v.shape, math.nan)
    return np.where(finite, v / top, math.nan)


def sample_categorical(p: np.ndarray, rng: np.random.Generator) -> int:
    """One draw from Cat(p) using a single uniform from `rng` (inverse CDF: reproducible, cheap)."""
    r = rng.random()
    c = 0.0
    for i in range(len(p) - 1):
        c += p[i]
        if r < c:
            return i
    return len(p) - 1


# ------------------------------------------------------------------------------ expected free energy
def predicted_outcomes(A: np.ndarray, qs_next: np.ndarray) -> np.ndarray:
    """Q(o | u) = A . Q(s' | u)  (A: (n_obs, n_states) column-stochastic; qs_next: (..., n_states))."""
    return qs_next @ A.T


def risk(qo: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Risk = D_KL[Q(o | u) || C] per row of qo."""
    return kl_divergence(qo, C, axis=-1)


def expected_ambiguity(A: np.ndarray, qs_next: np.ndarray) -> np.ndarray:
    """E_{Q(s'|u)} H[P(o | s')] per row of qs_next. Identically 0 for A = identity (our model)."""
    return qs_next @ entropy(A, axis=0)


def expected_free_energy(qs_next: np.ndarray, A_list: Sequence[np.ndarray], C_list: Sequence[np.ndarray]
                         ) -> np.ndarray:
    """One-step EFE of each action (paper eq. EFE_CAI with T = 1), SUMMED over all modalities m:

        G(u) = sum_m  D_KL[A_m Q(s'|u) || C_m]  +  E_{Q(s'|u)} H[A_m]

    qs_next: (n_actions, n_states) predicted next-state distributions; A_list[m]: (n_obs_m, n_states);
    C_list[m]: (n_obs_m,) preference distribution. Returns (n_actions,)."""
    G = np.zeros(qs_next.shape[0])
    for A, C in zip(A_list, C_list):
        G = G + risk(predicted_outcomes(A, qs_next), C) + expected_ambiguity(A, qs_next)
    return G


def action_distribution(G: np.ndarray, precision: float = 1.0, log_E: np.ndarray | float = 0.0,
                        axis: int = 0) -> np.ndarray:
    """Q(u) = sigma(ln E - precision * G) along `axis` (paper eq. actdist with the footnote's precision)."""
    return softmax(log_E - precision * np.asarray(G, dtype=float), axis=axis)


# ---------------------------------------------------------------------------------------------- DPEFE
def risk_per_state_action(B: np.ndarray, log_C: np.ndarray) -> np.ndarray:
    """K[u, s] = D_KL[B[u][:, s] || C] for a dense (n_actions, n_next, n_states) B and log C (n_next,)
    (A = identity). Used by the small hand-worked tests and as the reference for the factorised version."""
    Bp = np.maximum(B, 0.0)
    logB = np.log(np.where(Bp > 0, Bp, 1.0))
    return np.sum(Bp * (logB - log_C[None, :, None]), axis=1)


def dpefe_plan(K: np.ndarray, expect_next: "callable", horizon: int, plan_precision: float = 1.0
               ) -> Tuple[np.ndarray, np.ndarray]:
    """The DPEFE backward recursion (paper eqs. efeeqnpomdp, actdist, eq.rec.pl, eq_q-split).

    K[u, s]: EFE of taking u in s for the NEXT outcome only, D_KL[Q(o'|u, s) || C] (+ ambiguity, 0 here);
    expect_next(v) -> (n_actions, n_states): E_{Q(s'|s,u)}[v(s')] = B_u^T v for every (u, s).

        G_{T-1}(u|s) = K(u, s)
        Q_t(u|s)     = sigma(-plan_precision * G_t(u|s))
        G_t(u|s)     = K(u, s) + E_{Q(s'|s,u)} [ sum_u' Q_{t+1}(u'|s') G_{t+1}(u'|s') ]

    `horizon` T >= 1 is the number of look-ahead steps (T = 1: one-step planning, G = K). The future term is
    taken once over the JOINT next state (no per-modality over-counting). Returns (G_0, Q_0), each
    (n_actions, n_states): the EFE and the action distribution for the current step.

    Speed (same maths as dpefe_plan_reference, agreement ~1e-12, tests/test_agents_dp.py): inside the
    recursion only v = sum_u Q(u) G(u) is needed, so with 3 actions it is taken by a fused softmax over the
    three rows (no generic max / sum reductions over axis 0, no Q array); Q_0 is computed once at the end."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    G = K
    for _ in range(horizon - 1):
        G = K + expect_next(expected_efe(G, plan_precision))
    return G, action_distribution(G, plan_precision, axis=0)


def expected_efe(G: np.ndarray, precision: float = 1.0) -> np.ndarray:
    """v(s) = sum_u sigma(-precision * G(.|s))_u G(u|s), the EFE expected under the action distribution.
    Three actions: a fused softmax over the rows (one max, three exps, one division per state)."""
    if G.shape[0] != 3:
        Q = action_distribution(G, precision, axis=0)
        return np.sum(Q * G, axis=0)
    g0, g1, g2 = G
    x0, x1, x2 = -precision * g0, -precision * g1, -precision * g2
    m = np.maximum(np.maximum(x0, x1), x2)
    e0, e1, e2 = np.exp(x0 - m), np.exp(x1 - m), np.exp(x2 - m)
    return (e0 * g0 + e1 * g1 + e2 * g2) / (e0 + e1 + e2)


def dpefe_plan_reference(K: np.ndarray, expect_next: "callable", horizon: int, plan_precision: float = 1.0
                         ) -> Tuple[np.ndarray, np.ndarray]:
    """dpefe_plan as first written (generic softmax over axis 0 at every step): the reference the fused
    version is tested and benchmarked against (tests/test_agents_dp.py, bench/bench_dp_plan.py)."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    G = K
    Q = action_distribution(G, plan_precision, axis=0)
    for _ in range(horizon - 1):
        v = np.sum(Q * G, axis=0)  # expected EFE of the next action, per next state
        G = K + expect_next(v)
        Q = action_distribution(G, plan_precision, axis=0)
    return G, Q


# ------------------------------------------------------------------------------------ the model's B
class FactorisedB:
    """B as Dirichlet counts, factorised as the engine is: ball (ball-x, ball-y) dynamics do not depend on
    the action; the paddle's next bin depends on the action and its own bin:

        P(s' | s, u) = P(ball' | ball) * P(paddle' | paddle, u)

    Every observed joint transition (s, u) -> s' adds one count to ball[ball, ball'] and to
    paddle[u, paddle, paddle'] (counts are stored transposed, previous state first, for contiguous rows).
    Prior: each predictive distribution starts as a symmetric Dirichlet of TOTAL concentration `prior`
    (spread uniformly over its outcomes), so a column's prediction is (counts + prior / K) / (n + prior).
    The marginal counts over ball-x and ball-y are kept too, so the predicted ball-x / ball-y marginals
    (what the per-modality risk needs) are exact marginals of the joint prediction and cost O(38) / O(8).
    """

    def __init__(self, prior: float = 1.0) -> None:
        if not prior > 0:
            raise ValueError(f"B prior concentration must be > 0, got {prior}")
        self.prior = float(prior)
        self.ball = np.zeros((N_BALL, N_BALL))  # [ball, ball']
        self.ball_x = np.zeros((N_BALL, N_BALL_X))  # [ball, ball_x']
        self.ball_y = np.zeros((N_BALL, N_BALL_Y))  # [ball, ball_y']
        self.ball_n = np.zeros(N_BALL)
        self.paddle = np.zeros((N_ACTIONS, N_PADDLE_Y, N_PADDLE_Y))  # [u, paddle, paddle']
        self.paddle_n = np.zeros((N_ACTIONS, N_PADDLE_Y))
        self.version = 0  # bumps on every update: planners re-plan when it changed
        # Running sums S = sum_i (c_i + a_i) ln(c_i + a_i) per predictive distribution (a_i = prior / K):
        # with Z = n + prior, the entropy is H = ln Z - S / Z and D_KL[q || C] = S / Z - ln Z - cross / Z with
        # cross = sum_i (c_i + a_i) ln C_i, so one new count updates them in O(1) (see OneStepRisk).
        self._a = {k: self.prior / k for k in (N_BALL, N_BALL_X, N_BALL_Y, N_PADDLE_Y)}
        xlx = {k: a * math.log(a) for k, a in self._a.items()}
        self.S_ball = np.full(N_BALL, N_BALL * xlx[N_BALL])
        self.S_ball_x = np.full(N_BALL, N_BALL_X * xlx[N_BALL_X])
        self.S_ball_y = np.full(N_BALL, N_BALL_Y * xlx[N_BALL_Y])
        self.S_paddle = np.full((N_ACTIONS, N_PADDLE_Y), N_PADDLE_Y * xlx[N_PADDLE_Y])
        self._te = N_ACTIONS * N_STATES * math.log(N_STATES)  # TE(B), kept incrementally
        # The ball counts once more, sparse and row by row, for the planner (BallExpectation): a ball state has
        # few successors (<= 8 in a 70-episode session; 1.3 % of the 304 x 304 cells are ever non-zero), so
        # the expectation over P(ball' | ball) is a sparse product plus the prior's rank-one term. Row b keeps
        # its successors in slots 0.._succ_n[b]-1 of _succ_col / _succ_cnt (the slot of b -> b' never moves,
        # so a count is one increment); _ball_csr_structure maps the slots to a compact CSR.
        self._succ_cap = 8
        self._succ_col = np.zeros((N_BALL, self._succ_cap), dtype=np.int32)
        self._succ_cnt = np.zeros((N_BALL, self._succ_cap))
        self._succ_n = [0] * N_BALL
        self._succ_slot = {}  # b * N_BALL + b' -> slot in row b
        self._succ_version = 0  # bumps when a new successor appears (the CSR structure changes)
        self._csr_cache = None  # (_succ_version it was built at, (csr_array, source, rows)) for BallExpectation

    # -- learning
    @staticmethod
    def _xlx_step(c: float, a: float) -> float:
        """(c + 1 + a) ln(c + 1 + a) - (c + a) ln(c + a): the change of S when a cell's count c grows by 1."""
        return (c + 1.0 + a) * math.log(c + 1.0 + a) - (c + a) * math.log(c + a)

    def update(self, s: int, u: int, s_next: int) -> None:
        b, p = divmod(s, N_PADDLE_Y)
        b2, p2 = divmod(s_next, N_PADDLE_Y)
        bx2, by2 = divmod(b2, N_BALL_Y)
        a, step = self._a, self._xlx_step
        h_b_old, h_p_old = self.ball_entropy(b), self.paddle_entropy(u, p)
        self.S_ball[b] += step(float(self.ball[b, b2]), a[N_BALL])
        self.S_ball_x[b] += step(float(self.ball_x[b, bx2]), a[N_BALL_X])
        self.S_ball_y[b] += step(float(self.ball_y[b, by2]), a[N_BALL_Y])
        self.S_paddle[u, p] += step(float(self.paddle[u, p, p2]), a[N_PADDLE_Y])
        self.ball[b, b2] += 1.0
        slot = self._succ_slot.get(b * N_BALL + b2)
        if slot is None:
            slot = self._new_successor(b, b2)
        self._succ_cnt[b, slot] += 1.0
        self.ball_x[b, bx2] += 1.0
        self.ball_y[b, by2] += 1.0
        self.ball_n[b] += 1.0
        self.paddle[u, p, p2] += 1.0
        self.paddle_n[u, p] += 1.0
        self._te += (N_ACTIONS * N_PADDLE_Y * (self.ball_entropy(b) - h_b_old)
                     + N_BALL * (self.paddle_entropy(u, p) - h_p_old))
        self.version += 1

    def _new_successor(self, b: int, b2: int) -> int:
        """A first transition b -> b2: give it the next slot of row b (doubling every row's slots if full)."""
        slot = self._succ_n[b]
        if slot == self._succ_cap:
            grow = self._succ_cap
            self._succ_col = np.hstack([self._succ_col, np.zeros((N_BALL, grow), dtype=np.int32)])
            self._succ_cnt = np.hstack([self._succ_cnt, np.zeros((N_BALL, grow))])
            self._succ_cap += grow
        self._succ_col[b, slot] = b2
        self._succ_n[b] = slot + 1
        self._succ_slot[b * N_BALL + b2] = slot
        self._succ_version += 1
        return slot

    def _ball_csr_structure(self):
        """The CSR structure of BallExpectation's (304 x 305) matrix, (indptr, indices, source, rows): row b holds
        its successors in slot order, then column 304 (the prior); per entry, its source in [flat slot counts...,
        a] and its row. Rebuilt only when a new successor appeared since the last call, from a mask over the slot
        table (no sort: the CSR kernel does not need sorted columns)."""
        if self._csr_cache is None or self._csr_cache[0] != self._succ_version:
            cap = self._succ_cap
            n = np.array(self._succ_n, dtype=np.intp)
            used = np.ones((N_BALL, cap + 1), dtype=bool)  # the slots, then the prior entry in the last column
            np.less(np.arange(cap), n[:, None], out=used[:, :cap])
            flat = np.flatnonzero(used)  # row by row, the slots in order, the prior last
            cols = np.full((N_BALL, cap + 1), N_BALL, dtype=np.int32)
            cols[:, :cap] = self._succ_col
            sources = np.full((N_BALL, cap + 1), N_BALL * cap, dtype=np.intp)
            sources[:, :cap] = np.arange(N_BALL * cap).reshape(N_BALL, cap)
            indptr = np.zeros(N_BALL + 1, dtype=np.int32)
            np.cumsum(n + 1, out=indptr[1:])
            structure = (indptr, cols.ravel()[flat], sources.ravel()[flat], flat // (cap + 1))
            self._csr_cache = (self._succ_version, structure)
        return self._csr_cache[1]

    def ball_successors(self, b: int) -> Tuple[np.ndarray, np.ndarray]:
        """The ball states seen after ball state b and their counts (the sparse row of `ball`)."""
        n = self._succ_n[b]
        return self._succ_col[b, :n].copy(), self._succ_cnt[b, :n].copy()

    def ball_entropy(self, b: int) -> float:
        z = float(self.ball_n[b]) + self.prior
        return math.log(z) - float(self.S_ball[b]) / z

    def paddle_entropy(self, u: int, p: int) -> float:
        z = float(self.paddle_n[u, p]) + self.prior
        return math.log(z) - float(self.S_paddle[u, p]) / z

    def ball_entropies(self) -> np.ndarray:
        z = self.ball_n + self.prior
        return np.log(z) - self.S_ball / z

    def paddle_entropies(self) -> np.ndarray:
        z = self.paddle_n + self.prior
        return np.log(z) - self.S_paddle / z

    # -- predictions (Dirichlet means)
    def ball_prediction(self, b: int) -> np.ndarray:
        """P(ball' | ball = b), (304,)."""
        return (self.ball[b] + self.prior / N_BALL) / (self.ball_n[b] + self.prior)

    def ball_x_prediction(self, b: int) -> np.ndarray:
        return (self.ball_x[b] + self.prior / N_BALL_X) / (self.ball_n[b] + self.prior)

    def ball_y_prediction(self, b: int) -> np.ndarray:
        return (self.ball_y[b] + self.prior / N_BALL_Y) / (self.ball_n[b] + self.prior)

    def paddle_prediction(self, p: int) -> np.ndarray:
        """P(paddle' | paddle = p, u) for every u, (3, 8)."""
        return (self.paddle[:, p, :] + self.prior / N_PADDLE_Y) / (self.paddle_n[:, p, None] + self.prior)

    def ball_matrix(self, out: np.ndarray = None, rows=None) -> np.ndarray:
        """All ball predictions, rows = previous ball state: (304, 304), row b = P(ball' | b).
        With `out` and `rows`, only those rows of `out` are refreshed (a planner's cache)."""
        if out is None or rows is None:
            return (self.ball + self.prior / N_BALL) / (self.ball_n[:, None] + self.prior)
        rows = np.fromiter(rows, dtype=np.intp)
        out[rows] = (self.ball[rows] + self.prior / N_BALL) / (self.ball_n[rows, None] + self.prior)
        return out

    def paddle_matrix(self) -> np.ndarray:
        """(3, 8, 8), [u, p, p'] = P(p' | p, u)."""
        return (self.paddle + self.prior / N_PADDLE_Y) / (self.paddle_n[:, :, None] + self.prior)

    def next_state_distribution(self, s: int) -> np.ndarray:
        """Q(s' | s, u) for every u as a dense (3, 2432) array (tests / reference; agents use the factors)."""
        b, p = divmod(s, N_PADDLE_Y)
        return (self.ball_prediction(b)[None, :, None] * self.paddle_prediction(p)[:, None, :]).reshape(
            N_ACTIONS, N_STATES)

    def dense(self) -> np.ndarray:
        """The full (3, 2432, 2432) column-stochastic B (tests only: 142 MB in float64)."""
        Bb, Bp = self.ball_matrix(), self.paddle_matrix()
        # B[u, (b', p'), (b, p)] = Bb[b, b'] Bp[u, p, p']
        full = Bb[None, :, None, :, None] * Bp[:, None, :, None, :]  # [u, b, p, b', p']
        return full.reshape(N_ACTIONS, N_STATES, N_STATES).transpose(0, 2, 1).copy()

    def expect_next(self, v: np.ndarray) -> np.ndarray:
        """E_{Q(s'|s,u)}[v(s')] for all (u, s): (3, 2432), without the joint tensor.

        v[(b', p')] reshaped V (304, 8); result[u, (b, p)] = sum_{b', p'} Bb[b, b'] V[b', p'] Bp[u, p, p']."""
        return self.expect_next_with(self.ball_matrix(), self.paddle_matrix(), v)

    @staticmethod
    def expect_next_with(Bb: np.ndarray, Bp: np.ndarray, v: np.ndarray) -> np.ndarray:
        W = Bb @ v.reshape(N_BALL, N_PADDLE_Y)  # (304, 8): [b, p']
        # [u, b, p] = sum_q W[b, q] Bp[u, p, q], as one (304 x 8) @ (8 x 24) product
        R = W @ Bp.transpose(2, 0, 1).reshape(N_PADDLE_Y, N_ACTIONS * N_PADDLE_Y)  # [b, (u, p)]
        return R.reshape(N_BALL, N_ACTIONS, N_PADDLE_Y).transpose(1, 0, 2).reshape(N_ACTIONS, N_STATES)

    def expect_next_sparse(self, v: np.ndarray) -> np.ndarray:
        """expect_next from the sparse counts (BallExpectation): the same numbers, ~1e-12, at a fraction of the
        cost of the dense (304 x 304) product."""
        R = np.matmul(BallExpectation(self)(v.reshape(N_BALL, N_PADDLE_Y)),
                      paddle_transposed(self.paddle_matrix()))
        return R.reshape(N_ACTIONS, N_STATES)

    def total_entropy(self) -> float:
        """TE(B) of the implied joint B: the sum over all 3 x 2432 columns P(s' | s, u) of their entropy.
        H of a column is H(ball column) + H(paddle column), so TE = 3 * 8 * sum_b H_b + 304 * sum_{u,p} H_up.
        Uniform (no data): 3 * 2432 * ln 2432. Kept incrementally (O(1) per update)."""
        return self._te


def paddle_transposed(Bp: np.ndarray) -> np.ndarray:
    """(3, 8, 8) [u, p, p'] -> [u, p', p], contiguous: W (304, 8) @ it[u] is sum_q W[b, q] P(q | p, u)."""
    return np.ascontiguousarray(Bp.transpose(0, 2, 1))


class BallExpectation:
    """V -> E_{P(ball' | ball)}[V(ball', .)] for every ball state: the (304 x 304) @ (304 x k) product of the ball
    factor, from FactorisedB's sparse counts. With Z_b = n_b + prior and a = prior / 304,

        P(b' | b) = (c_bb' + a) / Z_b   so   E[V](b) = sum_b' (c_bb' / Z_b) V(b')  +  (a / Z_b) sum_b' V(b')

    one sparse product over the augmented V_aug = [V; sum_b' V(b')] (305 x k): row b of the matrix holds
    c_bb' / Z_b at the successors b' seen and a / Z_b in the extra column 304, so the prior's rank-one term
    comes out of the same product. The CSR's structure (which successors each row has) is cached in the
    FactorisedB until a new successor appears; only the values are refreshed here. A snapshot: build one per
    plan (the counts change every tick)."""

    def __init__(self, B: FactorisedB) -> None:
        self._indptr, self._indices, source, rows = B._ball_csr_structure()
        # entry values: the count of each successor slot, or a for the prior column (index 304 * cap of the
        # source), over Z of the entry's row
        numerators = np.append(B._succ_cnt.ravel(), B.prior / N_BALL)
        self.data = np.take(numerators, source)
        self.data *= np.reciprocal(B.ball_n + B.prior)[rows]

    def augmented(self, V_aug: np.ndarray, out: np.ndarray = None) -> np.ndarray:
        """E[V] from V_aug (305, k) whose last row is the column sum of the first 304 rows (into `out`, (304, k),
        if given)."""
        # the CSR structure is shared by every snapshot of the same counts' structure; only the values are this one's
        if _csr_matvecs is None or not V_aug.flags.c_contiguous:
            from scipy.sparse import csr_array

            product = csr_array((self.data, self._indices, self._indptr), shape=(N_BALL, N_BALL + 1)) @ V_aug
            if out is None:
                return product
            out[...] = product
            return out
        # scipy's own CSR kernel, called as `matrix @ V_aug` calls it, without building a csr_array per plan and
        # without the argument checks and dispatch around it (a DP-20 plan makes 19 of these products); it adds
        # into a zeroed output
        if out is None:
            out = np.zeros((N_BALL, V_aug.shape[1]))
        else:
            out.fill(0.0)
        _csr_matvecs(N_BALL, N_BALL + 1, V_aug.shape[1], self._indptr, self._indices, self.data, V_aug.ravel(),
                     out.ravel())
        return out

    def __call__(self, V: np.ndarray) -> np.ndarray:
        return self.augmented(np.vstack([V, V.sum(axis=0, keepdims=True)]))


def _scipy_csr_kernel():
    """scipy's compiled CSR x dense-block product (Y += A X), or None where this scipy has none (then the
    public `@` is used: the same kernel, the same numbers)."""
    try:
        from scipy.sparse._sparsetools import csr_matvecs
    except ImportError:  # a private module: tolerate a scipy that moved it
        return None
    return csr_matvecs


_csr_matvecs = _scipy_csr_kernel()


def dpefe_plan_factorised(K: np.ndarray, B: FactorisedB, horizon: int, plan_precision: float = 1.0) -> np.ndarray:
    """G_0 of dpefe_plan for the factorised B, in the form DpAgent plans with: the same recursion, the same
    numbers (agreement ~1e-11 with dpefe_plan_reference; tests/test_agents_dp.py, bench/bench_dp_plan.py).

    Per step: v = expected EFE under the plan's softmax (expected_efe_into, into the first 2432 entries of a
    reused buffer whose last 8 hold the column sums BallExpectation.augmented needs), the sparse ball
    expectation, then one batched (304 x 8) @ (8 x 8) product per action that lands directly in the (3, 2432)
    layout. Q_0 is not formed (the agent takes sigma(ln E - precision G_0) at the one state it acts in);
    dpefe_plan gives it."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if horizon == 1:
        return K.copy()
    ball = BallExpectation(B)
    BpT = paddle_transposed(B.paddle_matrix())
    ones = np.ones(N_BALL)
    scratch = np.empty((N_ACTIONS, N_STATES))
    den = np.empty(N_STATES)
    W = np.empty((N_BALL, N_PADDLE_Y))
    R = np.empty((N_ACTIONS, N_BALL, N_PADDLE_Y))
    R2 = R.reshape(N_ACTIONS, N_STATES)
    V_aug = np.empty((N_BALL + 1, N_PADDLE_Y))
    v, colsum = V_aug[:N_BALL].reshape(N_STATES), V_aug[N_BALL]
    G, G_next = K, np.empty_like(K)
    for _ in range(horizon - 1):
        expected_efe_into(G, plan_precision, scratch, den, v)
        np.dot(ones, V_aug[:N_BALL], out=colsum)
        np.matmul(ball.augmented(V_aug, out=W), BpT, out=R)
        G = np.add(K, R2, out=G_next)  # G was read (into v) before it is overwritten
    return G


def dpefe_plan_separable(kb: np.ndarray, kp: np.ndarray, B: FactorisedB, horizon: int,
                         plan_precision: float = 1.0) -> np.ndarray:
    """G_0 of dpefe_plan where the risk is separable, K(u, (b, p)) = kb(b) + kp(u, p): per-modality C, whose two
    ball modalities do not depend on the action (OneStepRisk.parts), on the factorised B. Then every G_t is
    separable too, G_t(u, b, p) = gb_t(b) + gp_t(u, p), with

        gb_t      = kb + P_ball gb_{t+1}                            (P_ball's rows sum to 1)
        gp_t(u,p) = kp(u, p) + sum_p' P(p' | p, u) vp_{t+1}(p')
        vp(p')    = sum_u sigma(-plan_precision gp(., p'))_u gp(u, p')

    because the softmax over u at (b', p') does not see the additive gb(b'): v_{t+1}(b', p') = gb(b') + vp(p'),
    and its expectation under P(b' | b) P(p' | p, u) is (P_ball gb)(b) + sum_p' P(p' | p, u) vp(p'). So a plan
    is a 304-vector recursion (one sparse mat-vec per step) and a (3 x 8) one: the same numbers as
    dpefe_plan_factorised (~1e-12; tests) at a fraction of its cost.

    A consequence for the science (docs/agents.md): G(u | b, p) - G(u' | b, p) does not depend on the ball
    state, so neither does the DP agent's action distribution. With this generative model (ball dynamics that
    no action changes, a risk summed per modality) the planner steers the paddle by its own bin and its learned
    paddle preferences alone."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    gb, gp = kb, kp
    if horizon > 1:
        ball = BallExpectation(B)
        Bp = B.paddle_matrix()  # (3, 8, 8) [u, p, p']
        V_aug = np.empty((N_BALL + 1, 1))
        for _ in range(horizon - 1):
            vp = expected_efe(gp, plan_precision)  # (8,): the softmax over the three actions per paddle bin
            V_aug[:N_BALL, 0] = gb
            V_aug[N_BALL, 0] = gb.sum()
            gb = kb + ball.augmented(V_aug)[:, 0]
            gp = kp + Bp @ vp
    return (gb[None, :, None] + gp[:, None, :]).reshape(N_ACTIONS, N_STATES)


# exp() of exponents in [-EXP_SAFE, EXP_SAFE] is a normal double times any EFE of this model; beyond, the softmax
# relative to STAY would overflow, or exp() return subnormal numbers (exponents below about -708: ~100x slower)
EXP_SAFE = 600.0


def expected_efe_into(G, precision, scratch, den, out) -> np.ndarray:
    """expected_efe for three actions into `out`: v = sum_u e_u G_u / sum_u e_u for any choice of the reference
    the exponents are taken from. Relative to STAY, e_STAY = 1 and 2 exponentials per state do; where some state's
    gap to STAY exceeds EXP_SAFE / precision nats (long sessions learn log C down to -800, and EFE gaps of ~900
    nats within one state), relative to each state's minimum (every e_u <= 1), with exponents below -EXP_SAFE
    raised to it: e^-600 ~ 3e-261 next to the minimum's 1 is nothing in double precision."""
    D = scratch[:2]
    np.subtract(G[2], G[:2], out=D)
    if precision != 1.0:
        D *= precision
    if D.max() < EXP_SAFE and D.min() > -EXP_SAFE:
        np.exp(D, out=D)
        np.add(D[0], D[1], out=den)
        den += 1.0
        D *= G[:2]
        np.add(D[0], D[1], out=out)
        out += G[2]
    else:
        np.minimum(G[0], G[1], out=den)
        np.minimum(den, G[2], out=den)
        np.subtract(den, G, out=scratch)
        if precision != 1.0:
            scratch *= precision
        np.maximum(scratch, -EXP_SAFE, out=scratch)
        np.exp(scratch, out=scratch)
        np.add(scratch[0], scratch[1], out=den)
        den += scratch[2]
        scratch *= G
        np.add(scratch[0], scratch[1], out=out)
        out += scratch[2]
    out /= den
    return out


class OneStepRisk:
    """The risk term of the paper's one-step EFE, D_KL[Q(o_m'|s,u) || C_m] summed over the modalities m, in
    O(1) per step (per-modality C only; equal to risk_at_state, tests).

    For one predictive distribution with Dirichlet counts c_i + a_i (total Z = n + prior), q_i = (c_i + a_i) / Z:

        D_KL[q || C] = sum_i q_i ln q_i - sum_i q_i ln C_i = (self_sum - cross_sum) / Z - ln Z

    self_sum  = sum_i (c_i + a_i) ln(c_i + a_i)   kept by FactorisedB (S_ball_x, S_ball_y, S_paddle): it is
                                                  -Z H(q) - Z ln Z, the negative entropy part of the risk
    cross_sum = sum_i (c_i + a_i) ln C_i          kept here (cross_x, cross_y, cross_p): Z E_q[ln C], the
                                                  expected log preference; rebuilt (a few mat-vecs) when C
                                                  changes, one addition per learned transition otherwise
    The ball's two modalities do not depend on the action (ball_risk); the paddle's does (paddle_risk[u]).
    """

    def __init__(self, B: FactorisedB, prefs: "Preferences") -> None:
        self.B, self.prefs = B, prefs
        self.refresh()

    def refresh(self) -> None:
        B, (lx, ly, lp) = self.B, self.prefs.log_C
        self._lx, self._ly, self._lp = lx.tolist(), ly.tolist(), lp.tolist()
        self.cross_x = B.ball_x @ lx + B._a[N_BALL_X] * float(np.sum(lx))
        self.cross_y = B.ball_y @ ly + B._a[N_BALL_Y] * float(np.sum(ly))
        self.cross_p = B.paddle @ lp + B._a[N_PADDLE_Y] * float(np.sum(lp))
        self._version = self.prefs.version
        self._b_version = B.version

    def on_update(self, s: int, u: int, s_next: int) -> None:
        """Call after B.update(s, u, s_next)."""
        if self._version != self.prefs.version or self._b_version != self.B.version - 1:
            self.refresh()  # C changed, or B learned something this object was not told about
            return
        self._b_version = self.B.version
        b, p = divmod(s, N_PADDLE_Y)
        b2, p2 = divmod(s_next, N_PADDLE_Y)
        self.cross_x[b] += self._lx[b2 // N_BALL_Y]
        self.cross_y[b] += self._ly[b2 % N_BALL_Y]
        self.cross_p[u, p] += self._lp[p2]

    def parts(self) -> Tuple[np.ndarray, np.ndarray]:
        """(kb, kp): the risk of the two ball modalities per ball state (304,), which no action changes, and the
        paddle modality's per action and paddle bin (3, 8); K[u, (b, p)] = kb[b] + kp[u, p]."""
        if self._version != self.prefs.version or self._b_version != self.B.version:
            self.refresh()
        B = self.B
        z = B.ball_n + B.prior
        kb = (B.S_ball_x + B.S_ball_y - self.cross_x - self.cross_y) / z - 2.0 * np.log(z)  # (304,)
        zp = B.paddle_n + B.prior
        kp = (B.S_paddle - self.cross_p) / zp - np.log(zp)  # (3, 8)
        return kb, kp

    def all_states(self) -> np.ndarray:
        """K[u, s] for every action and joint state, (3, 2432), from the same sums (= risk_all_states)."""
        kb, kp = self.parts()
        return (kb[None, :, None] + kp[:, None, :]).reshape(N_ACTIONS, N_STATES)

    def __call__(self, s: int):
        """Risk of [UP, DOWN, STAY] from joint state s, as Python floats: ball_risk + paddle_risk[u]."""
        if self._version != self.prefs.version or self._b_version != self.B.version:
            self.refresh()
        B = self.B
        b, p = divmod(s, N_PADDLE_Y)
        z = float(B.ball_n[b]) + B.prior
        lz = math.log(z)
        ball_risk = (float(B.S_ball_x[b]) + float(B.S_ball_y[b]) - float(self.cross_x[b])
                     - float(self.cross_y[b])) / z - 2.0 * lz  # ball-x + ball-y: the same for every action
        paddle_risk = []
        for u in range(N_ACTIONS):
            zp = float(B.paddle_n[u, p]) + B.prior
            paddle_risk.append((float(B.S_paddle[u, p]) - float(self.cross_p[u, p])) / zp - math.log(zp))
        return [ball_risk + r for r in paddle_risk]


def softmax3(g, precision: float, log_e=(0.0, 0.0, 0.0)):
    """sigma(ln E - precision * g) for three actions in plain Python (the per-step fast path)."""
    x = [log_e[i] - precision * g[i] for i in range(3)]
    m = max(x)
    e = [math.exp(v - m) for v in x]
    z = e[0] + e[1] + e[2]
    return np.array([e[0] / z, e[1] / z, e[2] / z])


# ---------------------------------------------------------------------------------- the model's C
class Preferences:
    """Learned prior preferences C from game outcomes (paper: C "drives control"; its learning rule is not
    given in the paper, so this is a documented choice, docs/agents.md):

    C = sigma(c) with log-preferences c (0 = uniform = the default prior). When an outcome arrives, every
    state observed in the last `window` ticks of the current rally (the one at the last act included, as
    its action produced the outcome) moves c by `rate`: +rate before a HIT (what precedes hits gains
    preference), -rate before a MISS (what precedes misses loses it). The authors' code had the sign
    reversed (docs/authors_code.md, defect 4).

    kind='modality' (default, as in the paper): one C per modality (ball-x 38, ball-y 8, paddle-y 8) and
    each windowed state updates its three bins. kind='joint': one C over the 2432 joint states.
    """

    def __init__(self, kind: str = "modality", rate: float = 1.0, window: int = 8) -> None:
        if kind not in ("modality", "joint"):
            raise ValueError(f"preference kind must be 'modality' or 'joint', got {kind!r}")
        if not rate >= 0:
            raise ValueError(f"preference rate must be >= 0, got {rate}")
        if int(window) != window or window < 1:
            raise ValueError(f"preference window must be an integer >= 1, got {window}")
        self.kind = kind
        self.rate = float(rate)
        self.window = int(window)
        if kind == "modality":
            self.log_pref = [np.zeros(n) for n in MODALITY_SIZES]
        else:
            self.log_pref = [np.zeros(N_STATES)]
        self.version = 0
        self._refresh()

    def _refresh(self) -> None:
        # ln C = c - logsumexp(c), computed directly: C itself may underflow to 0 once preferences are
        # strong, ln C stays finite (a very unpreferred outcome costs many nats, never infinitely many)
        self.log_C = [log_softmax(c) for c in self.log_pref]
        self.C = [np.exp(lc) for lc in self.log_C]
        self._te = float(sum(entropy(c) for c in self.C))

    def set_log_preferences(self, index: int, values) -> None:
        """Set one log-preference vector (index into log_pref) by hand, e.g. in tests or for a fixed C."""
        self.log_pref[index][:] = values
        self.version += 1
        self._refresh()

    def update(self, states: Sequence[int], outcome: str) -> None:
        """Apply the rule to the windowed states (joint indices), most recent last."""
        if outcome not in (Outcome.HIT, Outcome.MISS):
            raise ValueError(f"outcome must be 'hit' or 'miss', got {outcome!r}")
        if not states or self.rate == 0:
            return
        sign = self.rate if outcome == Outcome.HIT else -self.rate
        for s in list(states)[-self.window:]:
            if self.kind == "joint":
                self.log_pref[0][s] += sign
            else:
                b, p = divmod(s, N_PADDLE_Y)
                bx, by = divmod(b, N_BALL_Y)
                self.log_pref[0][bx] += sign
                self.log_pref[1][by] += sign
                self.log_pref[2][p] += sign
        self.version += 1
        self._refresh()

    def total_entropy(self) -> float:
        """TE(C): sum over the preference distributions (3 modalities, or the one joint C) of H."""
        return self._te

    def joint_log_C(self) -> np.ndarray:
        """ln C over the 2432 joint states (per-modality C: the product distribution's log, ln Cx+ln Cy+ln Cp;
        used only by the joint risk)."""
        if self.kind == "joint":
            return self.log_C[0]
        lx, ly, lp = self.log_C
        return (lx[:, None, None] + ly[None, :, None] + lp[None, None, :]).reshape(N_STATES)


# ------------------------------------------------------------------ risk on the factorised model
def risk_at_state(B: FactorisedB, prefs: Preferences, s: int) -> np.ndarray:
    """Risk D_KL[Q(o'|s,u) || C] of each action u from joint state s, (3,), summed over ALL modalities.

    Per-modality C: Q(o_m'|s,u) is the exact marginal of the joint prediction (ball-x and ball-y marginals
    of the ball factor; paddle-y of the paddle factor), so G(u) = KL_x + KL_y + KL_p(u) (the ball terms are
    the same for every u because the ball does not depend on the action, but they are part of G).
    Joint C: D_KL[Qb (x) Qp(u) || C] = -H(Qb) - H(Qp(u)) - Qb^T ln C Qp(u)."""
    b, p = divmod(s, N_PADDLE_Y)
    qp = B.paddle_prediction(p)  # (3, 8)
    if prefs.kind == "modality":
        lx, ly, lp = prefs.log_C
        qx, qy = B.ball_x_prediction(b), B.ball_y_prediction(b)
        kx = float(np.dot(qx, np.log(qx) - lx))
        ky = float(np.dot(qy, np.log(qy) - ly))
        kp = np.sum(qp * (np.log(qp) - lp), axis=1)
        return kx + ky + kp
    qb = B.ball_prediction(b)
    cross = (qb @ prefs.log_C[0].reshape(N_BALL, N_PADDLE_Y)) @ qp.T  # (3,)
    return -B.ball_entropy(b) - B.paddle_entropies()[:, p] - cross


def risk_all_states(B: FactorisedB, prefs: Preferences, Bb: np.ndarray = None, Bp: np.ndarray = None
                    ) -> np.ndarray:
    """K[u, s] = D_KL[Q(o'|s,u) || C] for every action and joint state, (3, 2432), vectorised."""
    Bp = B.paddle_matrix() if Bp is None else Bp
    hp = -np.sum(Bp * np.log(Bp), axis=2)  # (3, 8) entropy of each paddle column
    if prefs.kind == "modality":
        lx, ly, lp = prefs.log_C
        Qx = (B.ball_x + B.prior / N_BALL_X) / (B.ball_n[:, None] + B.prior)
        Qy = (B.ball_y + B.prior / N_BALL_Y) / (B.ball_n[:, None] + B.prior)
        kb = np.sum(Qx * (np.log(Qx) - lx), axis=1) + np.sum(Qy * (np.log(Qy) - ly), axis=1)  # (304,)
        kp = -hp - Bp @ lp  # (3, 8)
        return (kb[None, :, None] + kp[:, None, :]).reshape(N_ACTIONS, N_STATES)
    Bb = B.ball_matrix() if Bb is None else Bb
    hb = -np.sum(Bb * np.log(Bb), axis=1)  # (304,)
    W = Bb @ prefs.log_C[0].reshape(N_BALL, N_PADDLE_Y)  # (304, 8) [b, p']
    cross = np.einsum("bq,upq->ubp", W, Bp)
    return (-hb[None, :, None] - hp[:, None, :] - cross).reshape(N_ACTIONS, N_STATES)
