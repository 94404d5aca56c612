"""The neural record's reader, its pure parts (recorder/neural_record.py; the file itself, written by cl-sdk,
is read back in tests/cl_sdk/test_cl_neural_record.py and tests/test_cl_graph.py): the events' msgpack strings,
device time -> session time through the anchors, rates from spike times, finding the file, a missing h5py."""
import builtins
import json

import numpy as np
import pytest

from recorder.neural import region_rates_from_times
from recorder.neural_record import (NeuralRecordUnavailable, anchors, clock_anchor, find_neural_record,
                                    msgpack_text, read_neural_record, session_seconds)

msgpack = pytest.importorskip("msgpack")


@pytest.mark.parametrize("n", [0, 5, 31, 32, 255, 256, 70_000])  # fixstr, str8, str16, str32
def test_an_event_written_as_msgpack_reads_back_as_its_text(n):
    text = json.dumps({"event": "x", "pad": "é" * (n // 2)})[:max(n, 1)] if n else ""
    assert msgpack_text(msgpack.packb(text, use_bin_type=True)) == text


def test_what_is_no_msgpack_string_is_refused():
    for data in (b"", msgpack.packb(3), msgpack.packb({"a": 1}), msgpack.packb("abc")[:-1]):
        with pytest.raises(ValueError):
            msgpack_text(data)


def test_device_frames_map_to_session_seconds_through_the_latest_anchor():
    # LOCKSTEP: tick k at 1000 + 1500 k; every anchor on one line, so any frame maps exactly
    marks = anchors([{"event": "session_start", "tick": 0, "ts": 1000}, {"event": "hit", "tick": 10, "ts": 16_000},
                     {"event": "session_end", "tick": None, "ts": 99_999}])
    assert marks.tolist() == [[0, 1000], [10, 16_000]]
    frames = np.array([1000, 1000 + 1499, 1000 + 1500, 16_000 + 750, 500])
    np.testing.assert_allclose(session_seconds(frames, marks, 0.06, 25_000),
                               [0.0, 1499 / 25_000, 0.06, 0.6 + 0.03, -500 / 25_000])
    # REALTIME: a later anchor off the line re-anchors what follows it, and only that
    marks = anchors([{"tick": 0, "ts": 1000}, {"tick": 100, "ts": 1000 + 100 * 1500 + 250}])
    np.testing.assert_allclose(session_seconds(np.array([1000 + 99 * 1500, 1000 + 100 * 1500 + 250]), marks, 0.06,
                                               25_000), [99 * 0.06, 100 * 0.06])


def test_a_realtime_record_has_one_clock_anchor_that_later_events_do_not_move():
    # the bridge's first frame: stamp 0 at device frame 33045; later events carry the device's "now", off any line
    events = [{"event": "session_start", "tick": None, "ts": 32_985}, {"event": "rally_start", "tick": 0, "ts": 33_120},
              {"event": "clock_anchor", "tick": 0, "ts": 33_045, "stamp_ns": 0},
              {"event": "hit_feedback", "tick": 40, "ts": 33_045 + 40 * 1500 + 310}]
    assert clock_anchor(events) == (0.0, 33_045)
    assert clock_anchor([e for e in events if e["event"] != "clock_anchor"]) is None  # LOCKSTEP, older records
    assert clock_anchor([{"event": "clock_anchor", "ts": "33045", "stamp_ns": 0}]) is None  # not a frame number


def test_rates_from_spike_times_count_every_spike_over_the_time_covered():
    times = np.array([0.5, 1.5, 1.6, 10.5, 20.05])
    channels = np.array([1, 1, 2, 1, 1])
    minutes, rates = region_rates_from_times(times, channels, (0.0, 20.1), {"a": [1], "b": [1, 2]}, bin_s=10.0)
    np.testing.assert_allclose(minutes, [5 / 60, 15 / 60, 25 / 60])
    np.testing.assert_allclose(rates["a"][:2], [2 / 10, 1 / 10])  # 2 spikes on 1 channel in 10 s; then 1
    np.testing.assert_allclose(rates["b"][:2], [3 / 20, 1 / 20])  # 3 spikes over 2 channels x 10 s
    assert np.isnan(rates["a"][2])  # 0.1 s of the last bin covered: no rate from a sliver


def test_the_record_is_found_by_the_name_metrics_json_gives_else_by_its_suffix(tmp_path):
    assert find_neural_record(tmp_path) is None
    older, newer = tmp_path / "2026-01-01_00-00-00.000+00-00_neural_record.h5", \
        tmp_path / "2026-01-02_00-00-00.000+00-00_neural_record.h5"
    older.write_bytes(b"")
    newer.write_bytes(b"")
    assert find_neural_record(tmp_path) == newer
    (tmp_path / "metrics.json").write_text(json.dumps({"neural_record": {"file": older.name}}))
    assert find_neural_record(tmp_path) == older


def test_without_h5py_the_reader_says_how_to_get_it_in_one_line(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def no_h5py(name, *args, **kw):
        if name == "h5py":
            raise ImportError("no h5py")
        return real_import(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", no_h5py)
    with pytest.raises(NeuralRecordUnavailable, match=r"needs h5py: pip install 'dishbrain-rig\[neural\]'"):
        read_neural_record(tmp_path / "x.h5")


def test_a_file_that_is_no_record_is_refused_in_one_line(tmp_path):
    pytest.importorskip("h5py")
    bad = tmp_path / "bad_neural_record.h5"
    bad.write_text("not hdf5")
    with pytest.raises(ValueError, match="not a readable neural record") as exc:
        read_neural_record(bad)
    assert "\n" not in str(exc.value)
