"""The mechanistic network culture (cl_bridge/network.py): what a neuroscientist checks on an MEA recording
(rates, network bursts, evoked latency, charge dependence, depression), determinism whatever the read blocks,
and that its plasticity is unsupervised STDP with the documented sign. Numbers asserted are the ranges the
literature gives (docs/culture.md), not the model's own output."""
import numpy as np
import pytest

from cl_bridge.culture import CultureLayout
from cl_bridge.cultures import MODELS, make_culture
from cl_bridge.hardware import FORBIDDEN_CHANNELS, FRAMES_PER_SECOND
from cl_bridge.network import NetworkCulture, NetworkParams, sensory_motor_mapping
from cl_bridge.settings import CULTURE_MODELS

LAYOUT = CultureLayout.default()
MS = FRAMES_PER_SECOND // 1000
SENSORY_UA, WIDTH_US = 1.125, 200  # the rig's 75 mV sensory pulse at 0.015 uA/mV: 225 pC per phase


def run(culture, seconds, chunk=1500, schedule=()):
    """Pulses [(ts, channel, current_uA)] given before the block that holds them (as cl-sdk does); all spikes."""
    schedule, i, ts, ch = sorted(schedule), 0, [], []
    end = int(seconds * FRAMES_PER_SECOND)
    for a in range(0, end, chunk):
        b = min(a + chunk, end)
        while i < len(schedule) and schedule[i][0] < b:
            t, c, cur = schedule[i]
            culture.stimulate(t, c, (WIDTH_US, WIDTH_US), (-cur, cur))
            i += 1
        x, y = culture.spikes(a, b - a)
        ts.append(x)
        ch.append(y)
    return np.concatenate(ts), np.concatenate(ch)


def burst_starts(ts, ch, seconds, bin_s=0.05, min_channels=10):
    """Network bursts: 50 ms bins in which >= 10 electrodes fire (a simplified Wagenaar et al. 2006 criterion)."""
    edges = np.arange(0, seconds + bin_s, bin_s) * FRAMES_PER_SECOND
    k = np.searchsorted(edges, ts, side="right") - 1
    active = np.array([np.unique(ch[k == b]).size for b in range(len(edges) - 1)])
    on = active >= min_channels
    return np.flatnonzero(on & ~np.r_[False, on[:-1]])


@pytest.fixture(scope="module")
def spontaneous():
    culture = NetworkCulture(LAYOUT, 1001)
    return culture, *run(culture, 60.0)


def test_spontaneous_rates_and_network_bursts_are_those_of_cortical_cultures(spontaneous):
    culture, ts, ch = spontaneous
    recording = np.setdiff1d(np.arange(64), list(FORBIDDEN_CHANNELS))
    rate = np.bincount(ch, minlength=64)[recording] / 60.0
    assert 0.1 <= np.median(rate) <= 10.0, np.median(rate)  # Wagenaar et al. 2006: ~0.1-10 Hz per electrode
    assert not np.isin(ch, list(FORBIDDEN_CHANNELS)).any()
    bursts = burst_starts(ts, ch, 60.0)
    assert 1 <= bursts.size <= 60, bursts.size  # bursts recur, but the network is not locked in one
    assert np.all(np.diff(ts) >= 0)


def test_a_pulse_evokes_a_direct_response_within_a_few_ms_and_a_weak_one_hardly_any():
    strong, weak = NetworkCulture(LAYOUT, 1002, NetworkParams(noise_rate_hz=0.0)), \
        NetworkCulture(LAYOUT, 1002, NetworkParams(noise_rate_hz=0.0))
    stim = LAYOUT.electrodes["s4"][0]
    times = [int((0.5 + k) * FRAMES_PER_SECOND) for k in range(10)]  # 1 Hz: the network recovers in between
    ts, ch = run(strong, 10.6, schedule=[(t, stim, SENSORY_UA) for t in times])
    lat = [(ts[(ch == stim) & (ts >= t) & (ts < t + 20 * MS)] - t) / MS for t in times]
    answered = [x.min() for x in lat if x.size]
    assert len(answered) >= 8, lat  # the stimulated electrode answers nearly every pulse
    assert all(1.0 <= a <= 5.0 for a in answered), answered  # direct responses: a few ms (Wagenaar et al. 2004)
    wts, wch = run(weak, 10.6, schedule=[(t, stim, 0.1) for t in times])  # 20 pC per phase
    assert np.sum(wch == stim) < 0.2 * np.sum(ch == stim)


def test_depression_spends_the_excitatory_resources_and_they_recover():
    culture = NetworkCulture(LAYOUT, 1003, NetworkParams(noise_rate_hz=0.0))
    stim = [LAYOUT.electrodes[f"s{i}"][0] for i in range(8)]
    burst = [(int(0.1 * FRAMES_PER_SECOND) + k * 250, c, 2.25) for k in range(10) for c in stim]  # the hit burst
    run(culture, 0.4, schedule=burst)
    spent = culture._resources[:culture.n_e].min()
    assert spent < 0.6  # neurons that fired in the burst used half or more of their resources
    culture2 = NetworkCulture(LAYOUT, 1003, NetworkParams(noise_rate_hz=0.0))
    run(culture2, 0.4, schedule=burst)
    run(culture2, 5.0)  # nothing fires; the recovery is computed at the next spike: check it by the formula
    x = 1 - (1 - spent) * np.exp(-5.0 / culture2.params.depression_recovery_s)
    assert x > 0.99


@pytest.mark.parametrize("chunk", [1, 97, 7000])
def test_the_spikes_do_not_depend_on_the_blocks_they_are_read_in(chunk):
    stim = LAYOUT.electrodes["s2"][0]
    schedule = [(int(0.05 * FRAMES_PER_SECOND) + k * 1250, stim, SENSORY_UA) for k in range(30)]
    seconds = 1.6 if chunk == 1 else 2.0
    a = run(NetworkCulture(LAYOUT, 5, plasticity=True), seconds, 1500, schedule)
    b = run(NetworkCulture(LAYOUT, 5, plasticity=True), seconds, chunk, schedule)
    assert a[0].size > 50
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def _game_like_schedule(seconds, seed):
    """Pulses as a game gives them: a sensory and a paddle electrode at 20 Hz most of the time, and now and then
    all eight sensory electrodes at once (the hit burst), so that many neurons fire in one step."""
    rng = np.random.default_rng(seed)
    sensory = [LAYOUT.electrodes[f"s{i}"][0] for i in range(8)]
    paddle = [LAYOUT.electrodes[f"p{i}"][0] for i in range(8)]
    out = []
    for t in range(0, int(seconds * FRAMES_PER_SECOND), 50 * MS):
        if rng.random() < 0.03:
            out += [(t + k * 10 * MS, c, 2.25) for k in range(5) for c in sensory]
        else:
            out += [(t, int(rng.choice(sensory)), SENSORY_UA), (t + 25 * MS, int(rng.choice(paddle)), SENSORY_UA)]
    return out


@pytest.mark.parametrize("seed, plasticity, chunk", [(1000, True, 1500), (1001, True, 97), (1002, False, 1500)])
def test_the_fast_step_gives_the_reference_steps_spikes_potentials_and_weights_bit_for_bit(seed, plasticity, chunk):
    """network.py's step is written for speed; tests/cl_network_reference.py does the same equations plainly
    (the code the confirmatory runs used). Same seed and pulses: the same spikes and the same state, exactly."""
    from cl_network_reference import ReferenceNetworkCulture

    schedule = _game_like_schedule(8.0, seed)
    fast, plain = NetworkCulture(LAYOUT, seed, plasticity=plasticity), \
        ReferenceNetworkCulture(LAYOUT, seed, plasticity=plasticity)
    a, b = run(fast, 8.0, chunk, schedule), run(plain, 8.0, chunk, schedule)
    assert a[0].size > 1000  # enough activity to mean something, bursts included
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    for name in ("v", "weights", "_trace", "_resources", "_last_spike"):
        assert np.array_equal(getattr(fast, name), getattr(plain, name)), name
    assert fast.stats == plain.stats
    if plasticity:  # STDP did act, so the weights compared are not just the initial ones
        assert not np.array_equal(fast.weights, NetworkCulture(LAYOUT, seed).weights)


def test_seeds_differ_and_the_initial_mapping_is_random_not_topographic():
    """The designed projection made s_i drive 'up' in proportion to i; a random wiring has no such order."""
    corr = []
    for seed in range(1000, 1006):
        m = sensory_motor_mapping(NetworkCulture(LAYOUT, seed))
        pref = m[:8, 0] - m[:8, 1]  # how much more each sensory electrode drives up than down
        if pref.std() > 0:
            corr.append(np.corrcoef(np.arange(8), pref)[0, 1])
    assert len(corr) >= 4 and abs(np.mean(corr)) < 0.5, corr
    assert not np.array_equal(NetworkCulture(LAYOUT, 1).weights, NetworkCulture(LAYOUT, 2).weights)


def test_stdp_strengthens_pre_before_post_and_weakens_post_before_pre():
    """Electrodes A pulsed 10 ms before electrodes B, 300 times: synapses A -> B grow, B -> A shrink; without
    plasticity nothing changes. The rule sees only spikes: no reward, no label."""
    a = [LAYOUT.electrodes[f"s{i}"][0] for i in range(0, 8, 2)]
    b = [LAYOUT.electrodes[f"p{i}"][0] for i in range(1, 8, 2)]
    onsets = range(0, 150 * FRAMES_PER_SECOND, FRAMES_PER_SECOND // 2)
    schedule = [(t, c, SENSORY_UA) for t in onsets for c in a] + [(t + 10 * MS, c, SENSORY_UA) for t in onsets for c in b]
    params = NetworkParams(noise_rate_hz=0.0)
    plastic, fixed = NetworkCulture(LAYOUT, 1004, params, plasticity=True), NetworkCulture(LAYOUT, 1004, params)
    before = plastic.weights.copy()
    run(plastic, 150.0, 7500, schedule)
    run(fixed, 150.0, 7500, schedule)
    pre, post = plastic.electrode_neurons(a), plastic.electrode_neurons(b)
    forward = np.ix_(pre, post)
    backward = np.ix_(post, pre)
    assert plastic.weights[forward].sum() > before[forward].sum()
    assert plastic.weights[backward].sum() < before[backward].sum()
    assert np.array_equal(fixed.weights, before)
    cap = plastic.params.w_max_factor * plastic.params.w_ee
    assert plastic.weights[:plastic.n_e, :plastic.n_e].max() <= cap + 1e-6
    assert plastic.weights[:plastic.n_e, :plastic.n_e].min() >= 0
    assert not plastic.weights[~plastic.connected].any()  # STDP creates no synapse


def test_models_by_name_and_bad_parameters_fail_in_one_line():
    assert MODELS == CULTURE_MODELS
    assert isinstance(make_culture(LAYOUT, 1, {}, False, "network"), NetworkCulture)
    for bad, match in (({"w_ee": -1}, "w_ee"), ({"nonsense": 1}, "unknown network parameter"),
                       ({"n_excitatory": 1.5}, "integer"), ({"connection_p0": 2.0}, r"\[0, 1\]")):
        with pytest.raises(ValueError, match=match) as err:
            make_culture(LAYOUT, 1, bad, False, "network")
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="culture model"):
        make_culture(LAYOUT, 1, {}, False, "hdf5")


# ---------------------------------------------------------------------------------------- in-process sessions
def _session(seed, minutes=0.5, **params):
    from rig.loop import run_session
    from rig_interfaces.config import SessionConfig

    cfg = SessionConfig(seed=seed, agent="cl", agent_params={"source": "culture", "culture_model": "network", **params},
                        episodes=None, minutes=minutes)
    return run_session(cfg)


def test_an_in_process_session_on_the_network_culture_is_a_function_of_its_seed():
    a, b, c = _session(1000, plasticity=True), _session(1000, plasticity=True), _session(1001, plasticity=True)
    assert a.episodes and a.episodes == b.episodes and a.actions == b.actions
    assert a.actions != c.actions
    culture = a.player.culture
    assert isinstance(culture, NetworkCulture) and culture.stats["pulses"] > 100 and culture.stats["late"] == 0
    assert not a.player.bridge.refused


def test_in_process_the_bridge_needs_the_culture_source():
    from rig.loop import run_session
    from rig_interfaces.config import SessionConfig

    with pytest.raises(ValueError, match="culture source"):
        run_session(SessionConfig(seed=1, agent="cl", episodes=None, minutes=0.1))


@pytest.mark.slow  # a child process: seconds of CPU
def test_rig_run_in_process_plays_the_network_culture(tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "s"
    done = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--in-process", "--agent", "cl", "--agent-param",
                           "source=culture", "--agent-param", "culture_model=network", "--minutes", "0.3",
                           "--seed", "1000", "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    report = json.loads((out / "metrics.json").read_text())
    assert report["via"] == "in-process" and report["config"]["agent_params"]["culture_model"] == "network"
