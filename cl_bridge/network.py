"""A mechanistic in-silico culture: a spiking network of leaky integrate-and-fire neurons on the 8 x 8 array.

What it models (docs/culture.md, "The network culture", gives every parameter and its source):
  * neurons (80 % excitatory, 20 % inhibitory) placed at random over the array; each electrode records the
    neurons within `recording_radius_um` of it and stimulates those near it;
  * distance-dependent random connectivity, seeded: the initial sensory -> motor mapping is whatever the random
    wiring gives, not a solution;
  * spontaneous activity from Poisson synaptic noise (spontaneous release), and network bursts: recurrent
    excitation ignites a burst, short-term depression of the excitatory synapses (Tsodyks & Markram 1997) ends
    it, and the network recovers over seconds (Tsodyks, Uziel & Markram 2000);
  * evoked responses: a pulse depolarises the neurons near its electrode in proportion to its charge's efficacy
    and their distance; a neuron fires if it is not refractory (direct response, 2-3 ms), and the recurrent
    network carries the late, polysynaptic response (tens to hundreds of ms);
  * optionally (plasticity=True), pair-based STDP on the excitatory -> excitatory synapses (Song, Miller &
    Abbott 2000): unsupervised; the network knows nothing of the game beyond the pulses it receives.

Time is CL frames (25 kHz, 40 us); the network steps by 1 ms. The same interface as culture.Culture:
`stimulate(ts, channel, phase_us, current_uA)` and `spikes(from_ts, n_frames)`. It is a pure function of its
seed and the pulses it was given, whatever blocks it is read in: noise is drawn per fixed block of absolute time
(keyed by the seed and the block), and a pulse acts on the network `STIM_DELAY_STEPS` steps after it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from cl_bridge.culture import INPUTS, CultureLayout
from cl_bridge.hardware import CHANNEL_COUNT, FORBIDDEN_CHANNELS, FRAMES_PER_SECOND, GRID_SIDE

__all__ = ["NetworkParams", "NetworkCulture", "sensory_motor_mapping"]

STEP_FRAMES = 25  # 1 ms
STEP_S = STEP_FRAMES / FRAMES_PER_SECOND
NOISE_BLOCK_STEPS = 250  # noise is drawn per 250 ms block of absolute time
STIM_DELAY_STEPS = 2  # a pulse depolarises its neurons 2 ms later: the direct response's latency, and what
# keeps the model causal block by block (a pulse is always known before the steps it acts on are computed)


@dataclass(frozen=True)
class NetworkParams:
    """Every parameter of the network culture, with its unit (docs/culture.md gives each one's source)."""

    # geometry
    n_excitatory: int = 480
    n_inhibitory: int = 120
    electrode_pitch_um: float = 200.0  # 8 x 8 MEA at 200 um (Wagenaar et al. 2006's MCS arrays)
    margin_um: float = 100.0  # neurons also lie this far beyond the outer electrodes
    recording_radius_um: float = 100.0  # an electrode records the neurons within this distance
    # connectivity: p(connection) = connection_p0 * exp(-distance / connection_length_um); 0 = no distance
    # dependence (the default: with the rig's layout a distance-dependent wiring is itself topographic,
    # docs/culture.md "Wiring")
    connection_p0: float = 0.05
    connection_length_um: float = 0.0
    # leaky integrate-and-fire neurons (potentials in units of threshold - reset)
    membrane_tau_ms: float = 20.0
    refractory_ms: float = 2.0
    # synapses: the jump of the target's potential a spike gives at full resources (threshold = 1)
    w_ee: float = 0.4
    w_ei: float = 0.4  # excitatory -> inhibitory
    w_ie: float = 0.20  # inhibitory -> excitatory (subtracted)
    w_ii: float = 0.15
    depression_u: float = 0.5  # Tsodyks-Markram: fraction of resources a spike uses (excitatory synapses)
    depression_recovery_s: float = 0.8  # recovery time constant of those resources
    # spontaneous synaptic noise: Poisson kicks per neuron
    noise_rate_hz: float = 60.0
    noise_kick: float = 0.2
    # stimulation: the kick at distance d from the electrode is stim_kick * efficacy(Q) * exp(-d / stim_length_um)
    stim_kick: float = 3.0
    stim_length_um: float = 40.0
    half_response_charge_pc: float = 100.0
    response_charge_slope_pc: float = 30.0
    # STDP (plasticity=True): pair-based, all-to-all, additive, on excitatory -> excitatory synapses
    stdp_tau_ms: float = 20.0
    stdp_a_plus: float = 0.01  # weight change per pairing, in units of w_ee (0.005 of the cap, Song et al.)
    stdp_ratio: float = 1.05  # A- / A+
    w_max_factor: float = 2.0  # an excitatory synapse's weight stays in [0, w_max_factor * w_ee]

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"network parameter {f.name} must be a finite number >= 0, got {v!r}")
        for name in ("n_excitatory", "n_inhibitory"):
            if not isinstance(getattr(self, name), int):
                raise ValueError(f"network parameter {name} must be an integer, got {getattr(self, name)!r}")
        if self.n_excitatory < 1:
            raise ValueError("network parameter n_excitatory must be >= 1")
        for name in ("connection_p0", "depression_u"):
            if getattr(self, name) > 1:
                raise ValueError(f"network parameter {name} must be in [0, 1], got {getattr(self, name)!r}")
        for name in ("membrane_tau_ms", "depression_recovery_s", "stdp_tau_ms", "stim_length_um", "response_charge_slope_pc"):
            if getattr(self, name) <= 0:
                raise ValueError(f"network parameter {name} must be > 0")

    @staticmethod
    def from_dict(values: Mapping[str, Any]) -> "NetworkParams":
        known = {f.name for f in fields(NetworkParams)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown network parameter(s) {unknown}")
        return replace(NetworkParams(), **dict(values))


def electrode_positions_um(pitch_um: float) -> np.ndarray:
    """(64, 2) x, y of every channel's electrode: channel = column * 8 + row, row 0 at the bottom."""
    ch = np.arange(CHANNEL_COUNT)
    return np.stack([ch // GRID_SIDE, ch % GRID_SIDE], axis=1).astype(float) * pitch_um


def charge_efficacy(charge_pc: float, half_pc: float, slope_pc: float) -> float:
    """How effective a pulse of this charge per phase is, in [0, 1] (a logistic in the charge)."""
    return 1.0 / (1.0 + math.exp(-(charge_pc - half_pc) / slope_pc))


def _ee_synapses(connected_ee: np.ndarray, n: int) -> Tuple[tuple, tuple]:
    """The E -> E synapses, grouped by source (`out`) and by target (`in`): (start, synapse, other neuron) where
    synapse is the index into the flattened (n, n) weight matrix and group i spans start[i]:start[i + 1]."""
    pre, post = np.nonzero(connected_ee)  # sorted by source
    by_post = np.lexsort((pre, post))
    starts_out = np.searchsorted(pre, np.arange(connected_ee.shape[0] + 1))
    starts_in = np.searchsorted(post[by_post], np.arange(connected_ee.shape[1] + 1))
    return ((starts_out, pre * n + post, post), (starts_in, (pre * n + post)[by_post], pre[by_post]))


def _gather(groups: tuple, neurons: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """The synapses (and their other ends) of the given neurons' groups, one group after another."""
    starts, syn, other = groups
    if neurons.size == 1:
        i = int(neurons[0])
        return syn[starts[i]:starts[i + 1]], other[starts[i]:starts[i + 1]]
    lo, hi = starts[neurons], starts[neurons + 1]
    size = hi - lo
    at = np.repeat(lo - np.cumsum(size) + size, size) + np.arange(int(size.sum()))
    return syn[at], other[at]


class NetworkCulture:
    """The network's state and its two operations, in CL frames: `stimulate` (pulses in time order) and
    `spikes(from_ts, n_frames)` (the recorded spikes in that range, in time order; ranges never go back)."""

    def __init__(self, layout: Optional[CultureLayout] = None, seed: int = 0,
                 params: Optional[NetworkParams] = None, plasticity: bool = False) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"culture seed must be an integer >= 0, got {seed!r}")
        self.layout = layout if layout is not None else CultureLayout.default()
        self.params = p = params if params is not None else NetworkParams()
        self.plasticity = bool(plasticity)
        self.seed = int(seed)
        rng = np.random.default_rng([self.seed, 7])  # the wiring: fixed by the seed, drawn once
        self.n_e, n = p.n_excitatory, p.n_excitatory + p.n_inhibitory
        self.n = n
        span = (GRID_SIDE - 1) * p.electrode_pitch_um
        self.positions = rng.uniform(-p.margin_um, span + p.margin_um, size=(n, 2))
        d = np.linalg.norm(self.positions[:, None, :] - self.positions[None, :, :], axis=2)
        falloff = np.exp(-d / p.connection_length_um) if p.connection_length_um > 0 else 1.0
        connected = rng.random((n, n)) < p.connection_p0 * falloff
        np.fill_diagonal(connected, False)
        scale = np.empty((n, n))  # weights[pre, post]
        scale[:self.n_e, :self.n_e] = p.w_ee
        scale[:self.n_e, self.n_e:] = p.w_ei
        scale[self.n_e:, :self.n_e] = -p.w_ie
        scale[self.n_e:, self.n_e:] = -p.w_ii
        jitter = rng.uniform(0.5, 1.5, size=(n, n))  # synapses differ in strength
        self.weights = (connected * scale * jitter).astype(np.float32)
        self.connected = connected
        self._w_max = np.float32(p.w_max_factor * p.w_ee)  # STDP keeps every E->E synapse in [0, w_max]
        self._ee_out, self._ee_in = _ee_synapses(connected[:self.n_e, :self.n_e], n)
        # electrodes: what each records, what each pulse kicks
        electrodes = electrode_positions_um(p.electrode_pitch_um)
        de = np.linalg.norm(self.positions[:, None, :] - electrodes[None, :, :], axis=2)  # (n, 64)
        de[:, list(FORBIDDEN_CHANNELS)] = np.inf
        nearest = de.argmin(axis=1)
        self.channel_of = np.where(de[np.arange(n), nearest] <= p.recording_radius_um, nearest, -1)
        self._kick_of = [self._stimulated(de[:, c]) for c in range(CHANNEL_COUNT)]
        # state
        # the state that decays every step, in one buffer so that one multiply decays it all: the potentials, then
        # (only used with plasticity) the STDP traces; `v` and `_trace` are views of it (write them in place,
        # never rebind them)
        self._state = np.zeros(n + self.n_e, dtype=np.float32)
        self._state[:n] = rng.uniform(0, 1, n).astype(np.float32)
        self.v = self._state[:n]
        self._decay = np.float32(math.exp(-1.0 / p.membrane_tau_ms))
        self._refractory_steps = max(1, int(round(p.refractory_ms)))
        self._resources = np.ones(n)
        self._u = np.where(np.arange(n) < self.n_e, p.depression_u, 1.0)  # inhibitory synapses do not depress
        self._recovery_steps = np.where(np.arange(n) < self.n_e, p.depression_recovery_s / STEP_S, 1e-9)
        self._last_spike = np.full(n, -10**9, dtype=np.int64)
        self._trace = self._state[n:]  # STDP: sum over past spikes of exp(-age / tau)
        self._trace_decay = np.float32(math.exp(-1.0 / p.stdp_tau_ms))
        self._state_decay = np.concatenate([np.full(n, self._decay, np.float32),
                                            np.full(self.n_e, self._trace_decay, np.float32)])
        self._a_plus = np.float32(p.stdp_a_plus * p.w_ee)
        self._a_minus = np.float32(p.stdp_a_plus * p.stdp_ratio * p.w_ee)
        # per neuron, its outgoing then its incoming E -> E synapses, with the signed rate of each: -A- x the
        # target's trace (x + (-a t) is x - a t exactly), +A+ x the source's
        (so, syn_o, oth_o), (si, syn_i, oth_i) = self._ee_out, self._ee_in
        order = [np.r_[np.arange(so[i], so[i + 1]), len(syn_o) + np.arange(si[i], si[i + 1])] for i in range(self.n_e)]
        order = np.concatenate(order).astype(np.int64) if order else np.zeros(0, np.int64)
        self._ee_both_start = so + si
        self._ee_both_syn = np.r_[syn_o, syn_i][order]
        self._ee_both_other = np.r_[oth_o, oth_i][order]
        self._ee_both_rate = np.r_[np.full(len(syn_o), -self._a_minus, np.float32),
                                   np.full(len(syn_i), self._a_plus, np.float32)][order]
        self._syn = None  # the synaptic input of the next step (1 ms delay)
        self._recent: List[Tuple[int, np.ndarray]] = []  # (step, neurons) of the spikes still refractory
        self._kicks: Dict[int, np.ndarray] = {}  # step -> stimulation kick per neuron
        self._step: Optional[int] = None
        self._emitted_to: Optional[int] = None
        self._pending_ts: List[np.ndarray] = []
        self._pending_ch: List[np.ndarray] = []
        self._noise_block = (-1, None)
        self._last_pulse: Tuple[int, int] = (-1, -1)
        self.stats = {"pulses": 0, "spikes": 0, "late": 0}
        # optional observer of every spike, recorded or not: called as on_spikes(steps, neurons) with two int64
        # arrays (1 ms step, neuron index), once per stepped range; None (the default) costs nothing
        self.on_spikes = None

    # ------------------------------------------------------------------------------------------ stimulation
    def _stimulated(self, distance_um: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """The neurons a full-efficacy pulse on one electrode reaches (within 4 length constants) and its kick
        on each: stim_kick x exp(-distance / stim_length_um)."""
        p = self.params
        near = np.flatnonzero(distance_um < 4 * p.stim_length_um)
        return near, (p.stim_kick * np.exp(-distance_um[near] / p.stim_length_um)).astype(np.float32)

    def stimulate(self, timestamp: int, channel: int, phase_us: Sequence[float], current_uA: Sequence[float]) -> None:
        """One delivered pulse: its frame, channel and phases (durations in us, signed currents in uA)."""
        ts, channel, p = int(timestamp), int(channel), self.params
        if not 0 <= channel < CHANNEL_COUNT:
            return
        self.stats["pulses"] += 1
        charge_pc = max((abs(float(c)) * float(d) for d, c in zip(phase_us, current_uA)), default=0.0)
        efficacy = charge_efficacy(charge_pc, p.half_response_charge_pc, p.response_charge_slope_pc)
        idx, kick = self._kick_of[channel]
        if idx.size == 0 or efficacy <= 0:
            return
        step = -(-ts // STEP_FRAMES) + STIM_DELAY_STEPS
        if self._step is not None and step < self._step:
            self.stats["late"] += 1  # the caller broke the time order: counted, not applied
            return
        total = self._kicks.get(step)
        if total is None:
            total = self._kicks[step] = np.zeros(self.n, dtype=np.float32)
        total[idx] += np.float32(efficacy) * kick

    # ------------------------------------------------------------------------------------------ activity
    def spikes(self, from_ts: int, n_frames: int) -> Tuple[np.ndarray, np.ndarray]:
        """(timestamps, channels) of the recorded spikes in [from_ts, from_ts + n_frames), in time order."""
        from_ts, to_ts = int(from_ts), int(from_ts) + int(n_frames)
        if self._step is None:
            self._step, self._emitted_to = from_ts // STEP_FRAMES, from_ts
        end_step = -(-to_ts // STEP_FRAMES)
        if end_step > self._step:
            self._run(self._step, end_step)
            self._step = end_step
        return self._emit(max(from_ts, self._emitted_to), to_ts)

    def _emit(self, from_ts: int, to_ts: int) -> Tuple[np.ndarray, np.ndarray]:
        self._emitted_to = max(self._emitted_to, to_ts)
        if not self._pending_ts:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        ts, ch = np.concatenate(self._pending_ts), np.concatenate(self._pending_ch)
        later = ts >= to_ts
        self._pending_ts, self._pending_ch = ([ts[later]], [ch[later]]) if later.any() else ([], [])
        now = ~later & (ts >= from_ts)
        ts, ch = ts[now], ch[now]
        order = np.lexsort((ch, ts))
        return ts[order], ch[order]

    def _noise(self, block: int) -> np.ndarray:
        """(NOISE_BLOCK_STEPS, n) Poisson kicks of this block of absolute time, from the block's own stream."""
        if self._noise_block[0] != block:
            p = self.params
            rng = np.random.default_rng([self.seed, 0, block])
            count = rng.poisson(p.noise_rate_hz * STEP_S * NOISE_BLOCK_STEPS * self.n)
            noise = np.zeros(NOISE_BLOCK_STEPS * self.n, dtype=np.float32)
            np.add.at(noise, rng.integers(0, noise.size, count), np.float32(p.noise_kick))
            self._noise_block = (block, noise.reshape(NOISE_BLOCK_STEPS, self.n))
        return self._noise_block[1]

    def _run(self, start: int, end: int) -> None:
        """Advance the network over steps [start, end).

        Written for speed, not for reading: tests/cl_network_reference.py holds the same step done plainly, and
        tests/test_cl_network.py checks the two give the same spikes, potentials and weights bit for bit. Every
        float32 operation of the plain step is done here too, in the same order, on the values it can change:
        one multiply decays potentials and traces together, a step without a spike ends after one maximum, the
        refractory clamp touches only neurons that fired in the last steps, STDP only existing synapses."""
        v, w, n_e = self.v, self.weights, self.n_e
        plastic = self.plasticity
        state, decay = (self._state, self._state_decay) if plastic else (v, self._decay)
        kicks, recent, refractory = self._kicks, self._recent, self._refractory_steps
        peak = np.maximum.reduce
        fired_steps: List[int] = []
        fired_all: List[np.ndarray] = []
        noise, block_end = None, start
        for s in range(start, end):
            if s >= block_end:  # a new block of noise
                block = s // NOISE_BLOCK_STEPS
                noise, block_end = self._noise(block), (block + 1) * NOISE_BLOCK_STEPS
                base = block * NOISE_BLOCK_STEPS
            state *= decay
            v += noise[s - base]
            if self._syn is not None:
                v += self._syn
                self._syn = None
            if kicks:
                kick = kicks.pop(s, None)
                if kick is not None:
                    v += kick
            if recent:
                while recent and recent[0][0] < s - refractory:
                    recent.pop(0)
                for _, r in recent:
                    v[r] = 0.0
            if peak(v) < 1.0:
                continue
            fired = (v >= 1.0).nonzero()[0]
            recent.append((s, fired))
            v[fired] = 0.0
            # Tsodyks-Markram depression: resources recover since the last spike, then this spike uses a part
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
        """Pair-based STDP on E -> E synapses with the traces of earlier spikes (this step's pairs none):
        a spiking neuron's outgoing synapses are depressed by its targets' traces (post before pre), its
        incoming ones potentiated by their sources' traces (pre before post). Only existing synapses are
        touched (an absent one is 0 and would stay 0): first all the outgoing ones, then the incoming."""
        if fe.size == 0:
            return
        flat, trace, w_max = self.weights.reshape(-1), self._trace, self._w_max
        if fe.size == 1:  # one neuron: its outgoing and incoming synapses are apart, so one update does both
            i = int(fe[0])
            a, b = self._ee_both_start[i], self._ee_both_start[i + 1]
            syn, other, rate = self._ee_both_syn[a:b], self._ee_both_other[a:b], self._ee_both_rate[a:b]
            flat[syn] = np.minimum(np.maximum(flat[syn] + rate * trace[other], 0.0), w_max)
        else:
            syn, other = _gather(self._ee_out, fe)
            flat[syn] = np.minimum(np.maximum(flat[syn] - self._a_minus * trace[other], 0.0), w_max)
            syn, other = _gather(self._ee_in, fe)
            flat[syn] = np.minimum(np.maximum(flat[syn] + self._a_plus * trace[other], 0.0), w_max)
        trace[fe] += 1.0

    def _record(self, steps: List[int], fired: List[np.ndarray]) -> None:
        neurons = np.concatenate(fired)
        step = np.repeat(np.asarray(steps, dtype=np.int64), [f.size for f in fired])
        self.stats["spikes"] += int(neurons.size)
        if self.on_spikes is not None:
            self.on_spikes(step, neurons)
        ch = self.channel_of[neurons]
        seen = ch >= 0
        neurons, step, ch = neurons[seen], step[seen], ch[seen]
        # where in its 1 ms step: a fixed pseudo-random position per (neuron, step), no stream consumed
        offset = (neurons * 7919 + step * 104729 + self.seed) % STEP_FRAMES
        self._pending_ts.append(step * STEP_FRAMES + offset)
        self._pending_ch.append(ch.astype(np.int64))

    # ------------------------------------------------------------------------------------------ analysis
    def electrode_neurons(self, channels: Sequence[int]) -> np.ndarray:
        """The excitatory neurons an electrode set records."""
        return np.flatnonzero(np.isin(self.channel_of[:self.n_e], list(channels)))


def sensory_motor_mapping(culture: NetworkCulture) -> np.ndarray:
    """(16 inputs, 2 regions): the summed E -> E weight from the neurons an input electrode records (and
    stimulates) onto those of each motor region ('up', 'down'), direct synapses only: the culture's wiring of
    the game, read off its synapses (what an analysis of the mapping compares between minute 0 and 20)."""
    lay = culture.layout
    w = culture.weights[:culture.n_e, :culture.n_e]
    motors = [culture.electrode_neurons(lay.motor[m]) for m in ("up", "down")]
    out = np.zeros((len(INPUTS), 2))
    for i, name in enumerate(INPUTS):
        pre = culture.electrode_neurons(lay.electrodes[name])
        for j, post in enumerate(motors):
            out[i, j] = float(w[np.ix_(pre, post)].sum()) if pre.size and post.size else 0.0
    return out
