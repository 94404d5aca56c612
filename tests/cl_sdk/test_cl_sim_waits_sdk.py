"""cl_bridge.sim_waits on cl-sdk's real simulator: the bridge's reader waits politely in accelerated time, and how
either side waits changes no spike (needs cl-sdk; skips, saying why, where `import cl` fails)."""
import numpy as np
import pytest

from cl_bridge import sim_waits
from cl_bridge.culture import culture_config
from cl_bridge.device import FRAMES_PER_WINDOW, ClDevice
from cl_bridge.layout import load_layout
from cl_bridge.pulses import Pulse

from helpers import cl_sdk_skip_reason

pytest.importorskip("cl", reason=cl_sdk_skip_reason())

LAYOUT = load_layout(None)
S4 = LAYOUT.electrodes["s4"][0]


def windows(seed, n=30):
    cfg = culture_config(LAYOUT, False)
    with ClDevice(seed, "culture", culture_config=cfg, allowed_channels=LAYOUT.stimulable_channels) as device:
        out = []
        for k in range(n):
            ws = device.window_start(k)
            device.stimulate([Pulse(S4, 10_000, 200, 1.125)], ws)
            out.append(device.read_spike_counts(ws, FRAMES_PER_WINDOW))
        return np.array(out)


def test_an_accelerated_device_reads_with_a_polite_wait():
    import cl._sim._data_buffer as reader

    windows(3, n=2)
    assert isinstance(reader.time, sim_waits.PoliteTime)


def test_how_the_producer_waits_changes_no_spike(monkeypatch):
    polite = windows(5)
    monkeypatch.setenv(sim_waits.WAITS_ENV, "spin")  # the producer (a new subprocess) keeps cl-sdk's busy wait
    spinning = windows(5)
    assert polite.sum() > 30 and polite[:, S4].sum() > 0
    assert np.array_equal(polite, spinning)


def test_the_heartbeat_threads_stim_polling_is_slowed_only_while_an_accelerated_device_is_open():
    import cl.neurons as neurons

    sdk_value = neurons._STIM_PUBLISH_ACTIVE_INTERVAL_S
    cfg = culture_config(LAYOUT, False)
    with ClDevice(4, "culture", culture_config=cfg, allowed_channels=LAYOUT.stimulable_channels) as device:
        device.read_spike_counts(device.window_start(0), FRAMES_PER_WINDOW)
        assert neurons._STIM_PUBLISH_ACTIVE_INTERVAL_S == neurons._HEARTBEAT_INTERVAL_S > sdk_value
    assert neurons._STIM_PUBLISH_ACTIVE_INTERVAL_S == sdk_value  # closed: cl-sdk's own again
