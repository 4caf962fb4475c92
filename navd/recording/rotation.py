"""The daemon's recordings: one directory of MCAP files, rotated, capped, crash-safe.

* Files are ``navd-<vehicle>-<UTC start>-<n>.mcap`` (written as ``.part`` by
  :class:`navd.recording.writer.McapRecorder`, renamed when closed).
* Rotation: a new file after ``[recording] rotate_size_mb`` or
  ``rotate_minutes``, and on request (SIGHUP).
* Cap: after every rotation, the oldest *closed* files are deleted while the
  directory's recordings exceed ``max_total_mb`` (the open file is never
  deleted).
* Disk full (any ``OSError`` writing, flushing or opening): recording stops,
  the caller is told once through ``on_event`` (it publishes an Event and the
  state shows in diagnostics); later writes are counted as dropped.  Navigation
  and publishing never depend on the recorder.  :meth:`reopen` (SIGHUP) tries again.
* Start-up: every ``.part`` left by a crash is recovered into a finished file
  (:func:`navd.recording.reader.recover`).

Thread affinity: one owner thread (the daemon's recorder thread) calls
everything except :meth:`stats`, which only reads plain attributes.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import logging
import os
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from navd.config import Config
from navd.recording import wall_clock
from navd.recording.reader import recover
from navd.recording.writer import PART_SUFFIX, McapRecorder

log = logging.getLogger(__name__)

SESSION_METADATA = "navd.session"  # {"id": daemon run id, "file": 1-based number of the file in the run}

EventFn = Callable[[str, str, dict[str, Any]], None]


@dataclass(frozen=True, slots=True)
class JsonMessage:
    """A JSON message that is not a navd dataclass (e.g. /engine/advance, foxglove.LocationFix)."""

    schema_name: str
    schema: dict[str, Any]
    obj: dict[str, Any]

_SCHEMA_DIR = Path(__file__).resolve().parent / "schemas" / "foxglove"
_LOCATION_SCHEMA: dict[str, Any] | None = None


def location_schema() -> dict[str, Any]:
    global _LOCATION_SCHEMA
    if _LOCATION_SCHEMA is None:
        _LOCATION_SCHEMA = json.loads((_SCHEMA_DIR / "LocationFix.json").read_text())
    return _LOCATION_SCHEMA


def location_fix(t_ns: int, lat_deg: float, lon_deg: float, alt_m: float | None, std_h_m: float | None,
                 std_v_m: float | None, frame_id: str) -> dict[str, Any]:
    """A foxglove.LocationFix (ENU diagonal covariance when the stds are known)."""
    cov = [0.0] * 9
    cov_type = 0
    if std_h_m is not None:
        sv = std_v_m if std_v_m is not None else 2.0 * std_h_m
        cov[0] = cov[4] = std_h_m * std_h_m
        cov[8] = sv * sv
        cov_type = 2  # DIAGONAL_KNOWN
    return {
        "timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
        "frame_id": frame_id,
        "latitude": lat_deg,
        "longitude": lon_deg,
        "altitude": alt_m if alt_m is not None else 0.0,
        "position_covariance": cov,
        "position_covariance_type": cov_type,
    }


def _abort(rec: McapRecorder) -> None:
    """Close a recorder's file without finishing it; on a full disk the close itself fails."""
    try:
        rec.abort()
    except OSError as e:  # the buffered tail could not be written: the file is closed anyway
        log.debug("abort %s: %s", rec.part_path, e)
        with contextlib.suppress(Exception):
            rec._closed = True  # noqa: SLF001 - do not try again on a closed file


def recordings_in(directory: Path) -> list[Path]:
    """Closed recordings in ``directory``, oldest first (by modification time, then name)."""
    files = [p for p in directory.glob("*.mcap") if p.is_file()]
    return sorted(files, key=lambda p: (p.stat().st_mtime, p.name))


class RecordingManager:
    def __init__(
        self,
        config: Config,
        directory: str | os.PathLike[str] | None = None,
        *,
        on_event: EventFn | None = None,
        metadata: dict[str, dict[str, Any]] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        rc = config.recording
        self.config = config
        self.dir = Path(directory if directory is not None else rc.dir)
        self.rotate_bytes = int(rc.rotate_size_mb * 1e6)
        self.rotate_s = rc.rotate_minutes * 60.0
        self.max_total_bytes = int(rc.max_total_mb * 1e6)
        self.on_event = on_event
        self.metadata = metadata or {}
        self.clock = clock
        self.rec: McapRecorder | None = None
        self.state = "idle"  # idle | recording | stopped | closed
        self.error: str | None = None
        self.opened_at = 0.0
        self.files: list[str] = []  # every file this manager closed, in order
        self.deleted: list[str] = []
        self.recovered: list[str] = []
        self.messages = 0
        self.dropped = 0  # messages not written because recording is stopped
        self.bytes_closed = 0
        self._index = 0
        self.file_number = 0  # files opened in this session (1 = the session's first)
        self.session_id = uuid.uuid4().hex[:12]

    # ------------------------------------------------------------------ lifecycle

    def recover_parts(self) -> list[Path]:
        """Recover every ``*.mcap.part`` in the directory (left by a crash)."""
        out: list[Path] = []
        if not self.dir.is_dir():
            return out
        for part in sorted(self.dir.glob("*" + PART_SUFFIX)):
            try:
                path = recover(part)
            except Exception as e:  # a part with nothing recoverable: keep it, say so
                log.warning("cannot recover %s: %s", part, e)
                continue
            log.info("recovered %s -> %s", part.name, path.name)
            out.append(path)
            self.recovered.append(str(path))
        return out

    def _new_path(self) -> Path:
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
        while True:
            self._index += 1
            p = self.dir / f"navd-{self.config.vehicle.id}-{stamp}-{self._index:03d}.mcap"
            if not p.exists() and not Path(str(p) + PART_SUFFIX).exists():
                return p

    def open(self) -> bool:
        """Start a new file; False (recording stopped, event sent) if the disk refuses."""
        rc = self.config.recording
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            self.file_number += 1
            meta = dict(self.metadata)
            # replay needs the whole session: the engine's state carries over from file to file
            meta[SESSION_METADATA] = {"id": self.session_id, "file": str(self.file_number)}
            self.rec = McapRecorder(
                self._new_path(),
                config=self.config,
                metadata=meta,
                compression=rc.compression,
                chunk_size=rc.chunk_size_kib * 1024,
                flush_interval_s=rc.flush_interval_s,
                wall_clock=wall_clock.current(),  # log_time in UTC (host clock, or the demo's drive time)
            )
        except OSError as e:
            self.rec = None
            self._stop(e)
            return False
        self.opened_at = self.clock()
        self.state = "recording"
        self.error = None
        log.info("recording to %s", self.rec.part_path)
        return True

    def _close_current(self) -> Path | None:
        rec, self.rec = self.rec, None
        if rec is None:
            return None
        try:
            path = rec.close()
        except OSError as e:  # could not finish: the .part stays and is recovered at next start
            _abort(rec)
            self._stop(e)
            return None
        self.files.append(str(path))
        with contextlib.suppress(OSError):
            self.bytes_closed += path.stat().st_size
        return path

    def rotate(self, reason: str = "rotation") -> Path | None:
        """Close the current file and open the next; returns the closed file."""
        path = self._close_current()
        self.enforce_cap()
        if self.state != "stopped" or reason == "reopen":
            self.open()
        if path is not None and self.on_event:
            self.on_event("recording.rotated", f"{reason}: closed {path.name}", {"file": str(path), "reason": reason})
        return path

    def reopen(self) -> Path | None:
        """SIGHUP: close the current file (if any) and start a new one, also after a stop."""
        if self.state == "stopped":
            self.state = "idle"
        return self.rotate("reopen")

    def close(self) -> Path | None:
        path = self._close_current()
        if self.state != "stopped":
            self.state = "closed"
        return path

    def _stop(self, e: OSError) -> None:
        """Disk full or I/O error: stop recording, tell the daemon once."""
        if self.rec is not None:
            _abort(self.rec)
            self.rec = None
        first = self.state != "stopped"
        self.state = "stopped"
        self.error = f"{type(e).__name__}: {e.strerror or e}" + (f" (errno {e.errno})" if e.errno else "")
        if first:
            log.error("recording stopped: %s", self.error)
            if self.on_event:
                self.on_event("recording.stopped", f"recording stopped: {self.error}", {"error": self.error})

    # ------------------------------------------------------------------ writing

    def write(self, topic: str, item: Any, t_ns: int, seq: int, payload: bytes | None = None) -> bool:
        """Write one message (navd dataclass, raw bytes or :class:`JsonMessage`); False if not recorded.

        ``payload``: a navd dataclass's ``encode()`` bytes when the caller has them already."""
        rec = self.rec
        if rec is None:
            self.dropped += 1
            return False
        try:
            if isinstance(item, (bytes, bytearray, memoryview)):
                rec.write_raw(topic, bytes(item), t_ns, seq)
            elif isinstance(item, JsonMessage):
                rec.write_json(topic, item.schema_name, item.schema, item.obj, t_ns, seq)
            else:
                rec.write(topic, item, t_ns, seq, payload)
        except OSError as e:
            self._stop(e)
            self.dropped += 1
            return False
        self.messages += 1
        if rec.bytes_written >= self.rotate_bytes or self.clock() - self.opened_at >= self.rotate_s:
            self.rotate("size" if rec.bytes_written >= self.rotate_bytes else "time")
        return True

    def flush(self) -> None:
        """Flush and fsync now (stops recording on a disk error, never raises)."""
        if self.rec is None:
            return
        try:
            self.rec.flush()
        except OSError as e:
            self._stop(e)

    def maybe_flush(self) -> None:
        if self.rec is None:
            return
        try:
            self.rec.maybe_flush()
        except OSError as e:
            self._stop(e)

    # ------------------------------------------------------------------ cap

    def enforce_cap(self) -> list[Path]:
        """Delete the oldest closed recordings while the total exceeds ``max_total_mb``."""
        if not self.dir.is_dir():
            return []
        files = recordings_in(self.dir)
        sizes = {p: p.stat().st_size for p in files}
        total = sum(sizes.values())
        if self.rec is not None:
            total += self.rec.bytes_written
        removed: list[Path] = []
        for p in files:
            if total <= self.max_total_bytes:
                break
            try:
                p.unlink()
            except OSError as e:
                log.warning("cannot delete %s: %s", p, e)
                continue
            total -= sizes[p]
            removed.append(p)
            self.deleted.append(str(p))
            log.info("deleted %s (recordings over %.0f MB)", p.name, self.max_total_bytes / 1e6)
        if removed and self.on_event:
            self.on_event("recording.deleted", f"deleted {len(removed)} old recording(s) over the size cap",
                          {"files": [str(p) for p in removed]})
        return removed

    # ------------------------------------------------------------------ diagnostics

    @property
    def current_path(self) -> Path | None:
        rec = self.rec
        return rec.part_path if rec is not None else None

    def stats(self) -> dict[str, Any]:
        rec = self.rec
        out: dict[str, Any] = {
            "state": self.state,
            "dir": str(self.dir),
            "file": str(rec.part_path) if rec is not None else None,
            "bytes": rec.bytes_written if rec is not None else 0,
            "messages": self.messages,
            "dropped": self.dropped,
            "files_closed": len(self.files),
            "deleted": len(self.deleted),
            "recovered": len(self.recovered),
        }
        if self.error:
            out["error"] = self.error
        return out
