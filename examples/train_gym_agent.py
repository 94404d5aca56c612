#!/usr/bin/env python3
"""Tabular Q-learning on DishBrainPong-v0: the decoded stimulation (38 x 8 x 8 = 2432 states) x 3 actions.

Pure numpy. Trains for a fixed number of env steps (one step = one rally tick) over sessions of 70 rallies
with seeds --seed, --seed + 1, ..., then prints the mean hits per rally of the first and the last --block
rallies of training, and of the greedy policy and a uniformly random policy on the same held-out sessions.
Hits per rally are read from the env's episode table (finished rallies only), as the rig reports them.

Unlike the project's agents, which learn only from the feedback stimulation, this learner uses the env's
reward (+1 hit, -1 miss): it is the ordinary RL baseline the env exists for.

    .venv/bin/python examples/train_gym_agent.py                 # the full budget, under a minute on 2 cores
    .venv/bin/python examples/train_gym_agent.py --steps 20000   # a smoke run
"""
from __future__ import annotations

import argparse
import time
from typing import Callable, List

import gymnasium
import numpy as np

import pong_gym
from agent_node.decoding import N_STATES, Observation

EVAL_SEED_OFFSET = 1_000_000  # held-out sessions: far from any training seed


def state_index(obs) -> int:
    """The joint state index of a decoded observation (ball-x major, paddle-y minor)."""
    return Observation(int(obs[0]), int(obs[1]), int(obs[2])).index


def greedy(q: np.ndarray, rng: np.random.Generator) -> int:
    """argmax; at random where all three values are equal (a state never updated), so that no action is
    favoured by its index."""
    best = int(q.argmax())
    return int(rng.integers(3)) if q[best] == q.min() else best


def train(env, steps: int, seed: int, alpha: float, gamma: float, eps_start: float, eps_end: float,
          explore_fraction: float):
    """Q-learning with epsilon-greedy exploration, epsilon decaying linearly over the first
    `explore_fraction` of the budget. Returns Q, the hits of every finished rally in order, sessions played."""
    rng = np.random.default_rng(seed)
    Q = np.zeros((N_STATES, env.action_space.n))
    rally_hits: List[int] = []
    session = 0
    obs, _ = env.reset(seed=seed)
    s = state_index(obs)
    decay_steps = max(1, int(explore_fraction * steps))
    for t in range(steps):
        eps = eps_start + (eps_end - eps_start) * min(1.0, t / decay_steps)
        a = int(rng.integers(3)) if rng.random() < eps else greedy(Q[s], rng)
        obs, reward, terminated, truncated, _ = env.step(a)
        s2 = state_index(obs)
        # Bootstrap through the serve after a miss too: a session is one episode; only its end stops the return.
        target = reward if terminated else reward + gamma * Q[s2].max()
        Q[s, a] += alpha * (target - Q[s, a])
        s = s2
        if terminated or truncated:
            rally_hits += [e.hits for e in env.unwrapped.episodes]
            session += 1
            obs, _ = env.reset(seed=seed + session)
            s = state_index(obs)
    rally_hits += [e.hits for e in env.unwrapped.episodes]  # the session the budget interrupted
    return Q, rally_hits, session + 1


def evaluate(env, policy: Callable[[np.ndarray], int], rallies: int, seed: int) -> List[int]:
    """Hits of the first `rallies` finished rallies played by `policy` on the held-out sessions."""
    hits: List[int] = []
    session = 0
    while len(hits) < rallies:
        obs, _ = env.reset(seed=seed + EVAL_SEED_OFFSET + session)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            done = terminated or truncated
        hits += [e.hits for e in env.unwrapped.episodes]
        session += 1
    return hits[:rallies]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--steps", type=int, default=800_000, help="training budget in env steps (rally ticks)")
    p.add_argument("--block", type=int, default=200, help="rallies in the first / last block and in each evaluation")
    p.add_argument("--seed", type=int, default=0, help="first training session seed; also seeds exploration")
    p.add_argument("--alpha", type=float, default=0.1, help="learning rate")
    p.add_argument("--gamma", type=float, default=0.98, help="discount per step")
    p.add_argument("--eps-start", type=float, default=1.0, help="initial exploration rate")
    p.add_argument("--eps-end", type=float, default=0.05, help="final exploration rate")
    p.add_argument("--explore-fraction", type=float, default=0.5, help="share of the budget over which epsilon decays")
    args = p.parse_args(argv)
    if args.steps < 1 or args.block < 1:
        p.error("--steps and --block must be >= 1")

    env = gymnasium.make(pong_gym.ENV_ID)
    t0 = time.perf_counter()
    Q, hits, sessions = train(env, args.steps, args.seed, args.alpha, args.gamma, args.eps_start, args.eps_end,
                              args.explore_fraction)
    train_s = time.perf_counter() - t0
    print(f"trained {args.steps} steps ({len(hits)} finished rallies, {sessions} sessions) in {train_s:.1f} s "
          f"({1e6 * train_s / args.steps:.0f} us / step)")
    if len(hits) < 2 * args.block:
        print(f"note: fewer than 2 x {args.block} rallies: the blocks overlap")
    block = min(args.block, len(hits))
    if block:
        print(f"hits per rally, first {block} training rallies: {np.mean(hits[:block]):.2f}")
        print(f"hits per rally, last {block} training rallies:  {np.mean(hits[-block:]):.2f}")

    rng = np.random.default_rng(args.seed + 1)
    t0 = time.perf_counter()
    learned = evaluate(env, lambda obs: greedy(Q[state_index(obs)], rng), args.block, args.seed)
    random = evaluate(env, lambda obs: int(rng.integers(3)), args.block, args.seed)
    print(f"held-out sessions, {args.block} rallies each ({time.perf_counter() - t0:.1f} s):")
    print(f"  greedy learned policy: {np.mean(learned):.2f} hits per rally")
    print(f"  random policy:         {np.mean(random):.2f} hits per rally")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
