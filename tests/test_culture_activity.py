"""What the culture does, shown (recorder/culture_activity.py, issue 20 item 4): the network-burst detector on
synthetic spike trains whose bursts are placed by hand, the per-minute burst rate, the one way spikes come in,
the in-process culture's record (it observes and changes nothing), and `rig analyze` on a real in-process culture
session's folder."""
import json

import numpy as np
import pytest

from recorder.culture_activity import (CHANNEL, NEURON, Burst, BurstCriterion, activity_from_spikes,
                                       bursts_per_minute, channel_spikes, detect_network_bursts, follow_index,
                                       load_activity, load_mapping, unit_order)

RECORDING = [ch for ch in range(64) if ch not in (0, 4, 7, 56, 63)]  # 59 channels, as the rig's array


def background(seconds, rate_hz=1.0, seed=0):
    """Independent Poisson spikes at rate_hz on every recording channel: no network burst in it."""
    rng = np.random.default_rng(seed)
    n = rng.poisson(rate_hz * seconds * len(RECORDING))
    return rng.uniform(0, seconds, n), rng.choice(RECORDING, n)


def burst(at_s, channels=30, spikes_each=3, width_s=0.05, seed=1):
    """`channels` recording channels each firing `spikes_each` spikes within [at_s, at_s + width_s)."""
    rng = np.random.default_rng([seed, int(at_s * 1000)])
    chosen = rng.choice(RECORDING, channels, replace=False)
    return rng.uniform(at_s, at_s + width_s, channels * spikes_each), np.repeat(chosen, spikes_each)


def train(seconds, bursts_at=(), seed=0, **burst_kw):
    parts = [background(seconds, seed=seed)] + [burst(t, **burst_kw) for t in bursts_at]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


# ------------------------------------------------------------------------------------------------ detector
def test_background_firing_alone_has_no_network_burst():
    t, ch = background(600.0, seed=3)  # 10 minutes, ~35,000 spikes
    assert detect_network_bursts(t, ch, 600.0) == []


def test_every_placed_burst_is_found_once_where_it_was_placed():
    placed = [10.0, 25.3, 40.0, 61.7, 90.0, 110.2]
    t, ch = train(120.0, placed)
    found = detect_network_bursts(t, ch, 120.0)
    bin_s = BurstCriterion().bin_s
    assert len(found) == len(placed)
    for b, at in zip(found, placed):
        assert at - bin_s <= b.start_s <= at + bin_s  # the first bin holding the burst's onset
        assert b.end_s <= at + 0.05 + 2 * bin_s and b.end_s > b.start_s
        assert b.channels >= 30 and b.spikes >= 90  # its 30 channels x 3 spikes (plus any background inside)


def test_a_burst_on_a_few_channels_is_not_a_network_burst():
    t, ch = train(60.0, [20.0], channels=3, spikes_each=30)  # 90 spikes in 50 ms, but on 3 electrodes
    assert detect_network_bursts(t, ch, 60.0) == []
    t, ch = train(60.0, [20.0], channels=30, spikes_each=3)  # the same spikes over 30 electrodes
    assert len(detect_network_bursts(t, ch, 60.0)) == 1


def test_bursts_closer_than_the_merge_gap_are_one_and_further_apart_two():
    gap = BurstCriterion().merge_gap_s
    close = train(60.0, [20.0, 20.05 + gap / 2], width_s=0.05)
    far = train(60.0, [20.0, 20.5], width_s=0.05)
    assert len(detect_network_bursts(*close, 60.0)) == 1
    assert len(detect_network_bursts(*far, 60.0)) == 2


def test_the_threshold_follows_the_sessions_own_rate():
    """On a 10x livelier background, a burst only as dense as that background is no longer one (the threshold is
    a multiple of the mean rate), while a burst far above it still is."""
    criterion = BurstCriterion(rate_factor=4.0, min_spikes_per_bin=1, min_channels=10)
    rng = np.random.default_rng(5)
    n = rng.poisson(10.0 * 60 * len(RECORDING))  # 10 Hz per channel: ~5.9 spikes per 10 ms bin
    base = rng.uniform(0, 60, n), rng.choice(RECORDING, n)
    weak = burst(30.0, channels=20, spikes_each=1, width_s=0.05)  # +4 spikes per bin: under 4 x 5.9
    strong = burst(40.0, channels=50, spikes_each=4, width_s=0.05)  # +40 spikes per bin
    t = np.concatenate([base[0], weak[0], strong[0]])
    ch = np.concatenate([base[1], weak[1], strong[1]])
    found = detect_network_bursts(t, ch, 60.0, criterion)
    assert [round(b.start_s) for b in found] == [40]


def test_no_spikes_no_bursts():
    assert detect_network_bursts([], [], 60.0) == []


# ------------------------------------------------------------------------------------------------ per minute
def b(at):
    return Burst(at, at + 0.05, 100, 30)


def test_bursts_per_minute_counts_each_minute():
    bursts = [b(5), b(10), b(70), b(130), b(131), b(179)]
    assert bursts_per_minute(bursts, 180.0).tolist() == [2, 1, 3]


def test_a_partial_last_minute_is_a_rate_if_it_covers_half_a_minute_and_left_out_if_not():
    assert bursts_per_minute([b(10), b(130), b(140), b(145)], 150.0).tolist() == [1, 0, 6]  # 3 in 30 s
    assert bursts_per_minute([b(10), b(65)], 80.0).tolist() == [1]  # 20 s of minute 1: left out
    assert bursts_per_minute([], 0.0).size == 0


# ------------------------------------------------------------------------------------------------ spikes in
def test_spikes_come_in_sorted_and_neurons_map_to_their_channels():
    a = activity_from_spikes([0.3, 0.1, 0.2], [2, 0, 1], NEURON, channel_of=[5, -1, 9])
    assert a.times_s.tolist() == [0.1, 0.2, 0.3] and a.units.tolist() == [0, 1, 2]
    t, ch = channel_spikes(a)
    assert t.tolist() == [0.1, 0.3] and ch.tolist() == [5, 9]  # neuron 1 is recorded by no electrode
    c = activity_from_spikes([0.5], [17])  # channels by default: a unit is its channel
    assert c.unit == CHANNEL and c.n_units == 64 and channel_spikes(c)[1].tolist() == [17]


@pytest.mark.parametrize("times, units, kw, message", [
    ([0.1, 0.2], [1], {}, "differ in length"),
    ([-1.0], [1], {}, ">= 0"),
    ([float("nan")], [1], {}, "finite"),
    ([0.1], [64], {}, "in \\[0, 64\\)"),
    ([0.1], [1.5], {}, "integers"),
    ([0.1], [1], {"unit": "cell"}, "neuron or a channel"),
])
def test_bad_spikes_are_a_clear_error(times, units, kw, message):
    with pytest.raises(ValueError, match=message):
        activity_from_spikes(times, units, **kw)


def test_follow_index_is_plus_one_for_move_toward_the_ball_and_minus_one_for_away():
    inputs = [f"s{i}" for i in range(8)] + [f"p{i}" for i in range(8)]
    height = np.arange(8) / 7
    toward = np.zeros((16, 2))
    toward[:8, 0], toward[:8, 1] = height, 1 - height  # a high ball drives 'up'
    assert follow_index(inputs, toward) == pytest.approx(1.0)
    assert follow_index(inputs, toward[:, ::-1]) == pytest.approx(-1.0)
    assert np.isnan(follow_index(inputs, np.ones((16, 2))))


def test_raster_rows_group_units_by_region():
    a = activity_from_spikes([], [], NEURON, channel_of=[9, 3, -1, 9, 20, 3])
    row, bands = unit_order(a, {"motor up": [9], "sensory": [3]})
    assert sorted(row.tolist()) == list(range(6))
    assert {row[0], row[3]} == {0, 1} and {row[1], row[5]} == {2, 3} and row[4] == 4 and row[2] == 5
    assert [name for name, *_ in bands] == ["motor up", "sensory", "other channels", "not recorded"]


# ------------------------------------------------------------------------------------------------ the record
def _config(model, minutes=0.5, **params):
    from rig_interfaces.config import SessionConfig

    return SessionConfig(seed=1000, agent="cl", episodes=None, minutes=minutes,
                         agent_params={"source": "culture", "culture_model": model, **params})


def test_recording_the_network_culture_changes_nothing_it_does_and_keeps_every_spike():
    from cl_bridge.network import sensory_motor_mapping
    from rig.culture_player import CulturePlayer
    from rig.loop import run_session

    cfg = _config("network", plasticity=True)
    plain, recorded = run_session(cfg), run_session(cfg, record_culture=True)
    assert plain.player.record is None
    assert recorded.episodes == plain.episodes and recorded.actions == plain.actions
    record = recorded.player.record
    ms, units = record.spikes()
    assert ms.size == recorded.player.culture.stats["spikes"] > 0  # every spike of the model, recorded or not
    assert np.all(np.diff(ms.astype(np.int64)) >= 0) and units.max() < recorded.player.culture.n
    record.finish(0.5)
    assert record.mapping_minutes == [0.0, 0.5]
    fresh = CulturePlayer(cfg).culture  # the same seed's culture before any step: minute 0's mapping
    np.testing.assert_allclose(record.mappings[0], sensory_motor_mapping(fresh))
    np.testing.assert_allclose(record.mappings[-1], sensory_motor_mapping(recorded.player.culture))
    assert not np.allclose(record.mappings[0], record.mappings[-1])  # STDP moved the wiring in 30 s


def test_the_projection_cultures_record_is_its_channels_and_its_projection():
    from cl_bridge.culture import CultureParams, topographic_weights
    from rig.loop import run_session

    result = run_session(_config("projection", minutes=0.3), record_culture=True)
    record = result.player.record
    ms, units = record.spikes()
    assert record.unit == CHANNEL and ms.size > 0 and set(units.tolist()) <= set(RECORDING)
    np.testing.assert_allclose(record.mappings[0], topographic_weights(CultureParams().topography))


# ------------------------------------------------------------------------------------------------ rig analyze
@pytest.fixture(scope="module")
def culture_session(tmp_path_factory):
    """A real in-process culture session's folder (network culture, STDP, 1.5 simulated minutes)."""
    from helpers import rig

    out = tmp_path_factory.mktemp("culture") / "s"
    r = rig("run", "--in-process", "--agent", "cl", "--agent-param", "source=culture", "--agent-param",
            "culture_model=network", "--agent-param", "plasticity=true", "--minutes", "1.5", "--seed", "1000",
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "spikes.npz" in r.stdout and "rig analyze" in r.stdout  # the summary says where the record is
    return out


@pytest.mark.slow  # two child processes: seconds of CPU
def test_rig_analyze_draws_the_culture_beside_the_rallies(culture_session):
    from helpers import rig

    report = json.loads((culture_session / "metrics.json").read_text())
    written = report["culture_activity"]
    assert written["unit"] == NEURON and written["spikes_file"] == "spikes.npz" and written["spikes"] > 0
    activity = load_activity(culture_session)
    assert activity.times_s.size == written["spikes"] and activity.times_s.max() <= 1.5 * 60 + 0.1
    mapping = load_mapping(culture_session)
    assert mapping.minutes[0] == 0 and mapping.minutes[-1] == pytest.approx(1.5) and mapping.drive.shape[1:] == (16, 2)

    r = rig("analyze", str(culture_session))
    assert r.returncode == 0, r.stderr
    assert "network bursts" in r.stdout and "follow-the-ball index" in r.stdout
    for name in ("culture_activity.png", "culture_mapping.png", "rally_length.png"):
        assert (culture_session / name).stat().st_size > 10_000, name
    j = rig("analyze", str(culture_session), "--json")
    assert j.returncode == 0, j.stderr
    out = json.loads(j.stdout)
    episodes = (culture_session / "episodes.csv").read_text().count("\n") - 1
    assert out["metrics"]["episodes"] == episodes
    bursts = out["culture"]["activity"]
    assert bursts["spikes"] == written["spikes"] and bursts["bursts"] > 0  # the network bursts on its own
    assert sum(bursts["bursts_per_minute"][:1]) <= bursts["bursts"]
    assert out["culture"]["mapping"]["minutes"] == [0.0, pytest.approx(1.5)]


@pytest.mark.slow
def test_rig_analyze_warns_on_a_damaged_record_and_still_analyses_the_game(culture_session, tmp_path):
    import shutil

    from helpers import rig

    folder = tmp_path / "damaged"
    shutil.copytree(culture_session, folder)
    (folder / "spikes.npz").write_bytes(b"not an npz")
    for png in folder.glob("culture_*.png"):
        png.unlink()
    r = rig("analyze", str(folder))
    assert r.returncode == 0 and "window (min)" in r.stdout
    assert "unreadable, no culture figures" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (folder / "culture_activity.png").exists()


def test_rig_analyze_of_an_empty_folder_is_one_line(tmp_path):
    from helpers import rig

    r = rig("analyze", str(tmp_path))
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1
