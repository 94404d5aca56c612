"""A straightforward implementation of the network culture's step (cl_bridge/network.py), kept beside the tests
as the reference the optimised step must reproduce bit for bit: every step does every operation on every neuron
and every E -> E synapse (dense STDP over the whole weight matrix, dense refractory clamps, noise added with
np.add.at), exactly the equations of docs/culture.md "The network culture". It is the model's code as it stood
when the confirmatory runs of issue 20 were made (commit 73b5ff7), reshaped only to share the culture's state.

`ReferenceNetworkCulture` is a NetworkCulture whose `_run`, `_stdp` and `_noise` are these; everything else
(wiring, stimulation, recording, emission) is the culture's own, so a difference can only come from the step.
"""
from __future__ import annotations

from typing import List

import numpy as np

from cl_bridge.network import NOISE_BLOCK_STEPS, STEP_S, NetworkCulture


class ReferenceNetworkCulture(NetworkCulture):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        p = self.params
        self._w_cap = np.zeros((self.n_e, self.n_e), dtype=np.float32)  # STDP keeps E->E in [0, cap]
        self._w_cap[self.connected[:self.n_e, :self.n_e]] = p.w_max_factor * p.w_ee
        self._ref_recent: List[np.ndarray] = []  # spikes of the last refractory steps
        self._ref_noise = (-1, None)

    def _noise(self, block: int) -> np.ndarray:
        if self._ref_noise[0] != block:
            p = self.params
            rng = np.random.default_rng([self.seed, 0, block])
            count = rng.poisson(p.noise_rate_hz * STEP_S * NOISE_BLOCK_STEPS * self.n)
            noise = np.zeros(NOISE_BLOCK_STEPS * self.n, dtype=np.float32)
            np.add.at(noise, rng.integers(0, noise.size, count), np.float32(p.noise_kick))
            self._ref_noise = (block, noise.reshape(NOISE_BLOCK_STEPS, self.n))
        return self._ref_noise[1]

    def _run(self, start: int, end: int) -> None:
        v, w, n_e = self.v, self.weights, self.n_e
        fired_steps: List[int] = []
        fired_all: List[np.ndarray] = []
        plastic = self.plasticity
        for s in range(start, end):
            block, row = divmod(s, NOISE_BLOCK_STEPS)
            v *= self._decay
            v += self._noise(block)[row]
            if self._syn is not None:
                v += self._syn
                self._syn = None
            kick = self._kicks.pop(s, None)
            if kick is not None:
                v += kick
            for r in self._ref_recent:
                v[r] = 0.0
            fired = np.flatnonzero(v >= 1.0)
            if plastic:
                self._trace *= self._trace_decay
            if len(self._ref_recent) >= self._refractory_steps:
                self._ref_recent.pop(0)
            self._ref_recent.append(fired)
            if fired.size == 0:
                continue
            v[fired] = 0.0
            since = s - self._last_spike[fired]
            x = 1.0 - (1.0 - self._resources[fired]) * np.exp(-since / self._recovery_steps[fired])
            used = self._u[fired] * x
            self._resources[fired] = x - used
            self._last_spike[fired] = s
            self._syn = used.astype(np.float32) @ w[fired]
            if plastic:
                self._stdp(fired[fired < n_e])
            fired_steps.append(s)
            fired_all.append(fired)
        if fired_all:
            self._record(fired_steps, fired_all)

    def _stdp(self, fe: np.ndarray) -> None:
        if fe.size == 0:
            return
        w_ee, cap, trace = self.weights[:self.n_e, :self.n_e], self._w_cap, self._trace
        out = w_ee[fe] - self._a_minus * trace
        w_ee[fe] = np.minimum(np.maximum(out, 0.0), cap[fe])
        inc = w_ee[:, fe] + self._a_plus * trace[:, None]
        w_ee[:, fe] = np.minimum(np.maximum(inc, 0.0), cap[:, fe])
        trace[fe] += 1.0
