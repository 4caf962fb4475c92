"""navd.recording.rotation: rotation, size cap, disk full (a real small tmpfs), .part recovery."""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from navd.config import from_dict
from navd.model.samples import ImuSample
from navd.recording.reader import open_recording
from navd.recording.rotation import RecordingManager, recordings_in
from navd.recording.writer import McapRecorder


def imu(i: int) -> ImuSample:
    return ImuSample(t=i * 0.01, accel_mps2=[0.1 * i, 0.0, 9.8], gyro_radps=[0.0, 0.001 * i, 0.0], seq=i)


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_rotation_by_size_and_time_and_cap(tmp_path: Path) -> None:
    cfg = from_dict({"recording": {"rotate_size_mb": 1, "rotate_minutes": 0.5, "max_total_mb": 2,
                                   "compression": "none", "chunk_size_kib": 64}})
    events: list[str] = []
    clock = Clock()
    m = RecordingManager(cfg, tmp_path, on_event=lambda k, d, x: events.append(k), clock=clock)
    assert m.open()
    blob = os.urandom(50_000)
    for i in range(100):  # 5 MB of raw bytes -> ~5 files of 1 MB, cap keeps ~2 MB
        assert m.write("/raw/imu", blob, i * 1000, i + 1)
        m.flush()
    assert len(m.files) >= 4
    assert events.count("recording.rotated") == len(m.files)
    assert "recording.deleted" in events and m.deleted
    total = sum(p.stat().st_size for p in recordings_in(tmp_path))
    assert total <= 2e6
    # the oldest went first: every deleted file precedes every kept one
    kept = {str(p) for p in recordings_in(tmp_path)}
    assert all(m.files.index(d) < min(m.files.index(k) for k in kept if k in m.files) for d in m.deleted)
    # time rotation: 30 s of the injected clock
    n = len(m.files)
    m.write("/imu", imu(1), 1, 1)
    clock.t += 31.0
    m.write("/imu", imu(2), 2, 2)
    assert len(m.files) == n + 1
    m.close()
    for p in recordings_in(tmp_path):
        open_recording(p)  # every kept file is a finished, readable MCAP


def test_recover_parts_at_start(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "navd-x.mcap", flush_interval_s=None)
    for i in range(1, 201):
        rec.write("/imu", imu(i), i * 10_000_000, i)
        if i == 150:
            rec.flush()
    rec.abort()  # the process died: 150 messages were flushed, 50 were in the open chunk
    assert (tmp_path / "navd-x.mcap.part").exists()
    m = RecordingManager(from_dict({}), tmp_path)
    got = m.recover_parts()
    assert [p.name for p in got] == ["navd-x.mcap"]
    assert not (tmp_path / "navd-x.mcap.part").exists()
    r = open_recording(got[0])
    assert not r.recovered
    seqs = [msg.sequence for msg in r.messages("/imu")]
    assert seqs == list(range(1, 151))


@contextlib.contextmanager
def small_tmpfs(path: Path, size_kib: int) -> Iterator[Path]:
    path.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kib}k", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {p.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def test_disk_full_stops_recording_once_and_reopen_retries(tmp_path: Path) -> None:
    cfg = from_dict({"recording": {"compression": "none", "chunk_size_kib": 16, "flush_interval_s": 0.05}})
    with small_tmpfs(tmp_path / "fs", 200) as d:
        events: list[tuple[str, dict]] = []  # type: ignore[type-arg]
        m = RecordingManager(cfg, d, on_event=lambda k, t, x: events.append((k, x)))
        assert m.open()
        blob = os.urandom(20_000)
        ok = 0
        for i in range(50):  # 1 MB into 200 KiB
            if m.write("/raw/imu", blob, i, i + 1):
                ok += 1
            m.flush()
        assert m.state == "stopped"
        assert [k for k, _ in events] == ["recording.stopped"]  # told once
        assert "No space left" in (m.error or "") and "errno 28" in (m.error or "")
        assert 3 <= ok < 50 and m.dropped == 50 - ok
        assert not m.write("/imu", imu(1), 1, 1)  # later writes are counted, never raise
        st = m.stats()
        assert st["state"] == "stopped" and st["dropped"] == m.dropped
        # space is freed; SIGHUP (reopen) starts a new file
        for p in d.iterdir():
            p.unlink()
        m.reopen()
        assert m.state == "recording"
        assert m.write("/imu", imu(2), 2, 2)
        path = m.close()
        assert path is not None and open_recording(path).count("/imu") == 1
