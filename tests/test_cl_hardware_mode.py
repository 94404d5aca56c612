"""The bridge's hardware mode, against tests/cl_standin/cl: a stand-in for the `cl` package of a CL1 (the device
API only: is_simulator() False, a 25 kHz clock on the wall clock that starts far from 0, plans, reads). cl-sdk
1.0.0's own is_simulator() is always True, so this is how the hardware path is tested (docs/cl_bridge.md).
On hardware: LOCKSTEP and the simulator's data sources are refused with one line, nothing of cl.sim is touched
nor any of cl-sdk's simulator settings, the backend and system attributes are recorded, and REALTIME places
every window on the device's own clock."""
import importlib.util
import sys
import types
from pathlib import Path

import pytest

from cl_bridge.device import ClDevice, DeviceError, FRAMES_PER_WINDOW
from cl_bridge.faults import ORDER_REASON
from cl_bridge.layout import load_layout
from cl_bridge.pulses import Pulse

STANDIN = Path(__file__).resolve().parent / "cl_standin" / "cl" / "__init__.py"
LAYOUT = load_layout(None)
S = [LAYOUT.electrodes[f"s{i}"][0] for i in range(8)]
SIM_ENV = ("CL_SDK_ACCELERATED_TIME", "CL_SDK_VISUALISATION", "CL_SDK_RANDOM_SEED", "CL_SDK_REPLAY_START_OFFSET")


class Tripwire(types.ModuleType):
    """In place of cl.sim: any use of it is recorded (and fails)."""

    touched: list = []

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        Tripwire.touched.append(name)
        raise AssertionError(f"cl.sim.{name} used on hardware")


@pytest.fixture
def hardware(monkeypatch):
    spec = importlib.util.spec_from_file_location("cl", STANDIN)
    cl = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "cl", cl)
    spec.loader.exec_module(cl)
    Tripwire.touched = []
    monkeypatch.setitem(sys.modules, "cl.sim", Tripwire("cl.sim"))
    for name in SIM_ENV:
        monkeypatch.delenv(name, raising=False)
    return cl


def device(**kw):
    kw.setdefault("accelerated", False)
    return ClDevice(3, kw.pop("source", "device"), allowed_channels=LAYOUT.stimulable_channels, **kw)


def test_lockstep_is_refused_on_hardware_with_one_line(hardware):
    with pytest.raises(DeviceError) as refused:
        device(accelerated=True).open()
    text = str(refused.value)
    assert "\n" not in text and "LOCKSTEP" in text and "REALTIME" in text
    assert Tripwire.touched == []


@pytest.mark.parametrize("source", ["noise", "culture"])
def test_the_simulators_data_sources_are_refused_on_hardware(hardware, source):
    with pytest.raises(DeviceError, match=f"data source '{source}' is the simulator's") as refused:
        device(source=source).open()
    assert "\n" not in str(refused.value) and Tripwire.touched == []


def test_the_simulators_visualisation_server_is_refused_on_hardware(hardware):
    with pytest.raises(DeviceError, match="visualisation server is cl-sdk's simulator's"):
        device(visualisation=True).open()
    assert Tripwire.touched == []


def test_realtime_on_hardware_touches_nothing_of_the_simulator_and_records_the_device(hardware):
    import os

    with device() as dev:
        info = dev.info()
    assert Tripwire.touched == [] and not any(name in os.environ for name in SIM_ENV)
    assert info["backend"] == "hardware" and info["source"] == "device" and info["accelerated"] is False
    assert info["system_attributes"]["system_id"] == "cl1-standin-001"
    assert info["system_attributes"]["plugin"] == {"standin": {"firmware": "0.0-test"}}


def test_realtime_windows_follow_the_device_clock(hardware, tmp_path, monkeypatch):
    """The device's clock starts far from 0: the stimulated window starts after its now, the read window ends
    at or before it, and the plan runs at that window's start plus the pulse's onset, less its lead."""
    log = tmp_path / "standin.jsonl"
    monkeypatch.setenv("CL_STANDIN_LOG", str(log))
    with device() as dev:
        now = dev.timestamp()
        # 20 ms ahead, not the default 1 ms: the stand-in's clock is the wall clock, and a loaded machine can
        # deschedule the test between here and the plan long enough for the pulse to be refused as late, rightly
        ws, rs = dev.next_window_start(margin_us=20_000), dev.latest_window_start()
        assert now >= 987_654_321 and now < ws < now + FRAMES_PER_WINDOW
        assert rs + FRAMES_PER_WINDOW <= dev.timestamp() + dev.readout_lag and rs > now - 2 * FRAMES_PER_WINDOW
        assert dev.stimulate([Pulse(S[0], 1000, 200, 1.0)], ws) == 1
        counts = dev.read_spike_counts(rs)
    import json

    runs = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["run_at"] for r in runs] == [ws + (1000 - 80) // 40] and runs[0]["channels"] == [S[0]]
    assert counts.shape == (64,)


def test_plans_out_of_order_are_refused_before_the_device_would_raise(hardware):
    """The stand-in raises RunTimestampOrderError as the hardware is documented to; the device never lets it."""
    with device() as dev:
        ws = dev.next_window_start(margin_us=20_000)
        assert dev.stimulate([Pulse(S[0], 30_000, 200, 1.0)], ws) == 1
        # the next frame's window starts before that pulse's time: its early pulse would be out of order
        assert dev.stimulate([Pulse(S[1], 0, 200, 1.0), Pulse(S[2], 40_000, 200, 1.0)], ws + 40) == 1
        assert dev.refused[ORDER_REASON] == 1 and not any(r.startswith("sdk") for r in dev.refused)


def test_a_full_channel_queue_refuses_that_plan_and_plays_on(hardware, monkeypatch):
    monkeypatch.setenv("CL_STANDIN_QUEUE_FULL", "2")  # every second plan
    with device() as dev:
        # 20 ms ahead: with 5 ms a loaded machine (4 busy processes) descheduled the test long enough for its
        # first pulse to be refused as late, rightly, and only 1 of 3 was given
        ws = dev.next_window_start(margin_us=20_000)
        given = dev.stimulate([Pulse(S[0], 0, 200, 1.0), Pulse(S[1], 10_000, 200, 1.0),
                               Pulse(S[2], 20_000, 200, 1.0)], ws)
        assert given == 2 and dev.refused["sdk: ChannelQueueFull"] == 1


def test_a_lost_control_is_raised_for_the_node_to_end_the_session(hardware, monkeypatch):
    monkeypatch.setenv("CL_STANDIN_CONTROL_LOST", "1")
    with device() as dev:
        with pytest.raises(hardware.ControlRequiredError):
            dev.read_spike_counts(dev.latest_window_start())
