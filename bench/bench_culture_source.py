"""What handing a window's spikes to cl-sdk's producer costs, the two ways the culture source can do it.

    .venv-cl/bin/python bench/bench_culture_source.py [--spikes 12 36 72] [--repeats 2000]

In LOCKSTEP the producer makes each window on the serial path of the tick (game -> encoder -> bridge -> producer
-> bridge -> game), so every microsecond it spends per window is a microsecond per tick. Per window, after the
culture model has computed its spikes, the producer
  1. takes the source's spikes and turns each into its shared-memory record (`_coerce_spikes`), and
  2. packs every record into shared memory (`SpikeRecord.pack_into`), the same in both variants.
Variants, timed in turns in this one process (median over the repeats, us per window):
  plain    DataSourceSpike(samples=None): the producer makes a zero waveform and a record for each spike
  records  culture_source.spike_list: the SDK's records, sharing one read-only zero waveform, taken as they are
A real projection-culture session has ~36 spikes per window (a 1-minute session, seed 4, /bridge/spikes).
Prints the CPU model and /proc/loadavg before and after. Uses cl-sdk's private producer methods: cl-sdk 1.0.x only.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from procfs import cpu_model, loadavg  # noqa: E402  bench/procfs.py (this script's folder is on sys.path)


def _per_window_us(make, coerce, pack, n_spikes: int, repeats: int):
    """(make + coerce, pack) medians in us for one window of n_spikes spread over its 1,500 frames."""
    ts = [(i * 1500) // n_spikes for i in range(n_spikes)]
    ch = [(i * 37) % 64 for i in range(n_spikes)]
    handover, packing = [], []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        records = coerce(make(ts, ch))
        t1 = time.perf_counter_ns()
        pack(records)
        t2 = time.perf_counter_ns()
        handover.append((t1 - t0) / 1e3)
        packing.append((t2 - t1) / 1e3)
    return statistics.median(handover), statistics.median(packing)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--spikes", type=int, nargs="+", default=[12, 36, 72], help="spikes per window")
    parser.add_argument("--repeats", type=int, default=2000, help="windows timed per variant and size")
    args = parser.parse_args(argv)
    if any(n < 1 for n in args.spikes) or args.repeats < 1:
        parser.error("--spikes and --repeats must be >= 1")
    try:
        from cl._sim._data_buffer import SpikeRecord
        from cl._sim._data_producer import DataProducerWorker
        from cl.sim import DataSourceSpike
    except ImportError as exc:
        print(f"needs cl-sdk 1.0.x (the cl extra, e.g. .venv-cl/bin/python): {exc}", file=sys.stderr)
        return 2
    from cl_bridge.culture_source import spike_list

    producer = SimpleNamespace(_channel_count=64, _spike_to_record=DataProducerWorker._spike_to_record)
    buf = bytearray(SpikeRecord.SIZE * max(args.spikes))

    def coerce(spikes):
        return DataProducerWorker._coerce_spikes(producer, spikes, 0, 1500)

    def pack(records):
        for n, record in enumerate(records):
            record.pack_into(buf, n * SpikeRecord.SIZE)

    def plain(ts, ch):
        return [DataSourceSpike(timestamp=t, channel=c, samples=None, channel_mean_sample=0.0) for t, c in zip(ts, ch)]

    print(f"culture source -> producer hand-over; CPU {cpu_model()}; load {loadavg()} at the start")
    for n in args.spikes:
        figures = {}
        for _ in range(3):  # in turns, so that a change of machine speed falls on both variants alike
            for name, make in (("plain", plain), ("records", spike_list)):
                h, p = _per_window_us(make, coerce, pack, n, args.repeats // 3 or 1)
                figures.setdefault(name, []).append((h, p))
        line = "  ".join(f"{name} {statistics.median(h for h, _ in v):6.1f} us + pack "
                         f"{statistics.median(p for _, p in v):6.1f} us" for name, v in figures.items())
        print(f"  {n:3d} spikes/window: {line}")
    print(f"load {loadavg()} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
