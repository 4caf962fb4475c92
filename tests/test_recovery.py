"""A recording killed with SIGKILL mid-write is recovered up to its last flush."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from navd.model.samples import ImuSample, t_to_ns
from navd.recording.reader import open_recording, recover
from navd.recording.writer import McapRecorder, part_path

# The child writes 100 Hz IMU samples as fast as it can (t = seq / 100) with a 0.25 s flush
# interval and reports on stdout the number of messages on disk after each flush.
CHILD = r"""
import sys, time
from navd.recording.writer import McapRecorder
from navd.model.samples import ImuSample, t_to_ns
rec = McapRecorder(sys.argv[1], flush_interval_s=float(sys.argv[2]))
i = 0
flushes = rec.flushes
while True:
    rec.write("/imu", ImuSample(t=i / 100, accel_mps2=[0.0, 0.0, 9.81], gyro_radps=[0.0, 0.0, 0.001 * i], seq=i),
              t_to_ns(i / 100), i)
    i += 1
    if rec.flushes != flushes:
        flushes = rec.flushes
        print(i, flush=True)
    if i % 50 == 0:
        time.sleep(0.005)
"""


def test_sigkill_mid_write_recovers_up_to_last_flush(tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(out), "0.25"], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    reported: list[int] = []
    t_end = time.monotonic() + 30
    while len(reported) < 5 and time.monotonic() < t_end:
        line = proc.stdout.readline()
        if not line:
            break
        reported.append(int(line))
    time.sleep(0.1)  # kill in the middle of the next interval
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    rest = proc.stdout.read().split()
    proc.stdout.close()
    reported += [int(x) for x in rest]
    assert len(reported) >= 5, "child did not flush"
    assert proc.returncode == -signal.SIGKILL
    part = part_path(out)
    assert part.exists() and not out.exists()

    # The plain seeking reader cannot read the cut file...
    with open(part, "rb") as f, pytest.raises(Exception):  # noqa: B017 - mcap raises several kinds
        make_reader(f).get_summary()
    # ...open_recording streams it: every message flushed before the kill is there, in order.
    r = open_recording(part)
    assert r.recovered and r.recovery is not None
    seqs = [m.value.seq for m in r.messages("/imu")]
    last_flushed = reported[-1]
    assert len(seqs) >= last_flushed
    assert seqs == list(range(len(seqs)))
    # Loss is bounded by one flush interval (0.25 s of wall clock), not by the file size.
    assert r.recovery.messages == len(seqs)
    assert r.metadata["navd"]["version"]

    fixed = recover(part)
    assert fixed == out and out.exists() and not part.exists()
    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()  # indexed now
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(seqs)
    r2 = open_recording(fixed)
    assert not r2.recovered
    assert [m.value.seq for m in r2.messages("/imu")] == seqs
    assert int(r2.metadata["navd.recovery"]["messages"]) == len(seqs)


def test_cut_at_any_point_recovers_every_complete_chunk(tmp_path: Path) -> None:
    out = tmp_path / "full.mcap"
    with McapRecorder(out, chunk_size=8 * 1024, flush_interval_s=None) as rec:
        for i in range(3000):
            rec.write("/imu", ImuSample(t=i / 100, accel_mps2=[0.0, 0.0, 9.8], gyro_radps=[0.0, 0.0, 0.0], seq=i),
                      t_to_ns(i / 100), i)
    data = out.read_bytes()
    previous = -1
    for frac in (0.2, 0.5, 0.8, 0.999):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        r = open_recording(cut)  # no .part suffix: detected as unfinished by the missing footer
        assert r.recovered
        seqs = [m.value.seq for m in r.messages("/imu", log_time_order=False)]
        assert seqs == list(range(len(seqs)))
        assert len(seqs) >= previous
        previous = len(seqs)
        assert r.recovery is not None and r.recovery.bytes_lost > 0
    assert previous > 2500  # a cut in the summary section loses nothing of the data


def test_part_of_killed_writer_before_any_message(tmp_path: Path) -> None:
    out = tmp_path / "empty.mcap"
    rec = McapRecorder(out)
    rec.abort()  # what a crash leaves: header and metadata only
    r = open_recording(part_path(out))
    assert r.recovered and r.count("/imu") == 0
    assert "navd" in r.metadata
