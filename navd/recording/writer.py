"""MCAP recorder: navd messages as JSON with JSON Schema, raw device bytes, crash-bounded loss.

The file is written as ``<path>.part`` and renamed to ``<path>`` by :meth:`McapRecorder.close`.
Every ``flush_interval_s`` (checked on each write and by :meth:`maybe_flush`) the open chunk is
closed, written and the file ``fsync``-ed, so a crash (SIGKILL, power loss) loses at most that
much; :func:`navd.recording.reader.recover` turns the ``.part`` back into an indexed file.

The mcap Writer is not thread-safe: give a recorder one owner thread (or one asyncio task).
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from navd import __version__
from navd.config import Config
from navd.model.samples import TOPIC_TYPES
from navd.model.schema import compact_json, encode, schema_bytes, schema_name
from navd.recording import wall_clock as wc

log = logging.getLogger(__name__)

PART_SUFFIX = ".part"
RAW_ENCODING = ""  # schemaless channel: the bytes exactly as the device sent them
METADATA_NAME = "navd"

UNTRUSTED_KEY = "navd.source"  # channel metadata: messages written as free JSON (write_json)
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def part_path(path: str | os.PathLike[str]) -> Path:
    """Where a recording is written before it is closed."""
    p = Path(path)
    return p.with_name(p.name + PART_SUFFIX)


def _metadata_str(value: Any) -> str:
    # MCAP metadata is str -> str; structured values are stored as JSON text.
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class McapRecorder:
    """Write one MCAP recording.

    ``config`` is stored as JSON text (the resolved configuration; the defaults when None) in the
    ``navd`` metadata record together with the navd version.  ``metadata`` adds records: a dict of
    name -> {key: value}; non-string values are stored as JSON text; keys given under ``"navd"``
    are merged into navd's own record (e.g. ``source``, ``import_options``).

    ``flush_interval_s=None`` never flushes on time (offline conversion: chunks close on size).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        config: Config | None = None,
        metadata: dict[str, dict[str, Any]] | None = None,
        compression: str = "zstd",
        chunk_size: int = 512 * 1024,
        flush_interval_s: float | None = 1.0,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: wc.WallClock | None = None,  # log_time = t + its offset (UTC); None: the navd timeline
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression: {compression!r} is not one of {', '.join(_COMPRESSION)}")
        self.path = Path(path)
        self.part_path = part_path(self.path)
        self.flush_interval_s = flush_interval_s
        self.compression = compression
        self.messages_written = 0
        self.counts: dict[str, int] = {}
        self.flushes = 0
        self._closed = False
        self.clock = clock  # for flush_interval_s [s]; injectable for tests
        self._last_flush = clock()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.part_path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._writer.start(profile="", library=f"navd {__version__}")
        self._channels: dict[str, int] = {}
        self._schemas: dict[tuple[str, bytes], int] = {}

        navd_meta: dict[str, Any] = {
            "version": __version__,
            "config": (config if config is not None else Config()).to_json(),
        }
        extra = dict(metadata or {})
        navd_meta.update(extra.pop(METADATA_NAME, {}))
        self._writer.add_metadata(METADATA_NAME, {k: _metadata_str(v) for k, v in navd_meta.items()})
        self.log_time_offset_ns = wall_clock.offset_ns if wall_clock is not None else 0
        if wall_clock is not None:
            extra[wc.METADATA_NAME] = wall_clock.metadata()
        for name, record in extra.items():
            self._writer.add_metadata(name, {k: _metadata_str(v) for k, v in record.items()})
        # Header and metadata on disk now: even a file killed in its first second is recognisable.
        self.flush()

    # ------------------------------------------------------------------ channels

    def _schema_id(self, name: str, data: bytes) -> int:
        key = (name, data)
        sid = self._schemas.get(key)
        if sid is None:
            sid = self._writer.register_schema(name, SchemaEncoding.JSONSchema, data)
            self._schemas[key] = sid
        return sid

    def _channel(self, topic: str, encoding: str, schema_id: int, metadata: dict[str, str] | None = None) -> int:
        cid = self._writer.register_channel(topic, encoding, schema_id, metadata or {})
        self._channels[topic] = cid
        return cid

    # ------------------------------------------------------------------ writing

    def write(self, topic: str, msg: Any, log_time_ns: int, sequence: int = 0) -> None:
        """Write a navd message dataclass (on its TOPIC_TYPES topic, or any other topic)."""
        cid = self._channels.get(topic)
        if cid is None:
            expected = TOPIC_TYPES.get(topic)
            if expected is not None and not isinstance(msg, expected):
                raise TypeError(f"{topic} carries {expected.__name__}, not {type(msg).__name__}")
            cls = type(msg)
            cid = self._channel(topic, MessageEncoding.JSON, self._schema_id(schema_name(cls), schema_bytes(cls)))
        self._add(cid, topic, encode(msg), log_time_ns, sequence)

    def write_raw(self, topic: str, data: bytes, log_time_ns: int, sequence: int = 0) -> None:
        """Write device bytes unchanged on a schemaless channel (/raw/imu, /raw/nmea, /raw/can)."""
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channel(topic, RAW_ENCODING, 0)
        self._add(cid, topic, bytes(data), log_time_ns, sequence)

    def write_json(
        self,
        topic: str,
        schema_name: str,
        schema: dict[str, Any] | bytes,
        obj: dict[str, Any],
        log_time_ns: int,
        sequence: int = 0,
    ) -> None:
        """Write any other JSON message (e.g. foxglove.LocationFix) with its JSON Schema.

        ``schema`` is a dict or the schema file's bytes (stored unchanged).
        """
        cid = self._channels.get(topic)
        if cid is None:
            if isinstance(schema, bytes):
                data = schema
            else:
                data = json.dumps(schema, separators=(",", ":"), sort_keys=True).encode()
            # not serialised from a navd dataclass: the reader validates this channel even in a navd file
            cid = self._channel(topic, MessageEncoding.JSON, self._schema_id(schema_name, data), {UNTRUSTED_KEY: "json"})
        payload = compact_json(wc.shift_timestamp(obj, self.log_time_offset_ns))
        self._add(cid, topic, payload, log_time_ns, sequence)

    def _add(self, cid: int, topic: str, data: bytes, log_time_ns: int, sequence: int) -> None:
        if self._closed:
            raise ValueError(f"recording {self.path} is closed")
        t = int(log_time_ns) + self.log_time_offset_ns
        if t < 0:
            raise ValueError(f"{topic}: log_time_ns must be >= 0 (MCAP times are unsigned), got {t}")
        self._writer.add_message(cid, log_time=t, data=data, publish_time=t, sequence=int(sequence))
        self.messages_written += 1
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.maybe_flush()

    # ------------------------------------------------------------------ durability

    def maybe_flush(self) -> bool:
        """Flush and fsync if ``flush_interval_s`` has passed since the last flush."""
        if self.flush_interval_s is None or self._closed:
            return False
        if self.clock() - self._last_flush >= self.flush_interval_s:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk, write it and fsync: everything written so far survives a crash."""
        if self._closed:
            return
        self._writer.flush()
        os.fsync(self._file.fileno())
        self.flushes += 1
        self._last_flush = self.clock()

    @property
    def bytes_written(self) -> int:
        """Bytes handed to the file so far (the open chunk is not counted until it is flushed)."""
        return self._file.tell() if not self._closed else self.path.stat().st_size

    def close(self) -> Path:
        """Write the summary and index, fsync, rename ``.part`` to the final name; returns it."""
        if self._closed:
            return self.path
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        os.replace(self.part_path, self.path)
        _fsync_dir(self.path.parent)
        self._closed = True
        log.debug("closed %s: %d messages", self.path, self.messages_written)
        return self.path

    def abort(self) -> None:
        """Close the file without finishing it (the ``.part`` stays for recovery)."""
        if not self._closed:
            self._closed = True
            try:
                self._file.close()
            except OSError as e:
                # e.g. a full disk: the buffered tail is lost, what was flushed stays recoverable
                log.warning("recording %s: closing after an error lost unflushed data: %s", self.part_path, e)

    @property
    def closed(self) -> bool:
        return self._closed

    def stats(self) -> dict[str, Any]:
        """Recorder state for Diagnostics.recorder."""
        return {
            "file": str(self.path if self._closed else self.part_path),
            "bytes": self.bytes_written,
            "messages": self.messages_written,
            "flushes": self.flushes,
        }

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
