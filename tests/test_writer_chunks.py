"""navd.recording.writer's fast chunk builder writes the very bytes of mcap's own (records, message
indexes, chunk indexes, CRCs, summary), and the file reads back with mcap's reader."""

from __future__ import annotations

import io
import random

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from navd.recording.writer import _FastChunkBuilder, install_fast_chunks


def write(fast: bool, compression: CompressionType, seed: int = 1) -> bytes:
    rnd = random.Random(seed)
    out = io.BytesIO()
    w = Writer(out, chunk_size=4096, compression=compression)
    if fast:
        assert install_fast_chunks(w)
    w.start(profile="", library="test")
    w.add_metadata("navd", {"k": "v"})
    sid = w.register_schema("navd.ImuSample", "jsonschema", b'{"type":"object"}')
    chans = [w.register_channel("/imu", "json", sid), w.register_channel("/raw/imu", "", 0)]
    t = 1_000_000_000
    for i in range(3000):
        t += rnd.randint(-2_000_000, 10_000_000)  # log times also step back (several sources)
        data = bytes(rnd.getrandbits(8) for _ in range(rnd.randint(0, 300)))
        w.add_message(chans[i % 2], log_time=max(t, 0), data=data, publish_time=max(t, 0) + i, sequence=i)
        if i == 1000:
            w.flush()  # the daemon's flush_interval_s: a short chunk
        if i == 1500:
            chans.append(w.register_channel("/nav/state", "json", sid))  # a channel inside a chunk
    w.finish()
    return out.getvalue()


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD, CompressionType.LZ4])
def test_fast_chunks_write_the_same_file_as_mcap(compression: CompressionType) -> None:
    mine, theirs = write(True, compression), write(False, compression)
    assert mine == theirs
    msgs = list(make_reader(io.BytesIO(mine)).iter_messages())
    assert len(msgs) == 3000
    assert [m.sequence for _s, _c, m in sorted(msgs, key=lambda x: x[2].sequence)] == list(range(3000))


def test_install_refuses_a_started_or_foreign_writer() -> None:
    w = Writer(io.BytesIO())
    assert install_fast_chunks(w)
    assert isinstance(w._Writer__chunk_builder, _FastChunkBuilder)  # type: ignore[attr-defined]
    assert not install_fast_chunks(w)  # already replaced: not a plain mcap ChunkBuilder
