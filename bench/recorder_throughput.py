"""McapRecorder write cost, flush+fsync cost, and open_recording read cost.

    .venv/bin/python bench/recorder_throughput.py
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

from navd.model.samples import ImuSample, t_to_ns
from navd.recording.reader import open_recording
from navd.recording.writer import McapRecorder

N = 20_000


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "bench.mcap"
        samples = [ImuSample(t=i / 100, accel_mps2=[0.1 + i * 1e-6, -0.2, 9.81], gyro_radps=[0.001, -0.002, 0.003 * i % 1],
                             t_device=i / 100, seq=i) for i in range(N)]
        rec = McapRecorder(out, flush_interval_s=None)
        flush_ms = []
        t0 = time.perf_counter()
        for i, s in enumerate(samples):
            rec.write("/imu", s, t_to_ns(s.t), i)
            if i % 100 == 99:  # one flush per second of 100 Hz data
                f0 = time.perf_counter()
                rec.flush()
                flush_ms.append((time.perf_counter() - f0) * 1e3)
        dt = time.perf_counter() - t0 - sum(flush_ms) / 1e3
        rec.close()
        size = out.stat().st_size
        print(f"write: {dt / N * 1e6:.1f} us/message (ImuSample JSON, zstd), file {size / N:.0f} B/message "
              f"with a flush per 100 messages")
        print(f"flush+fsync: p50 {statistics.median(flush_ms):.2f} ms, max {max(flush_ms):.2f} ms")
        r = open_recording(out)
        for validate in (True, False):
            t0 = time.perf_counter()
            n = sum(1 for _ in r.messages("/imu", validate=validate))
            print(f"read decoded (validate={validate}): {(time.perf_counter() - t0) / n * 1e6:.1f} us/message")
        t0 = time.perf_counter()
        n = sum(1 for _ in r.messages("/imu", decode=False, log_time_order=False))
        print(f"read raw bytes, file order: {(time.perf_counter() - t0) / n * 1e6:.1f} us/message")


if __name__ == "__main__":
    main()
