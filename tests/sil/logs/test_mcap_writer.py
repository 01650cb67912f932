"""The fast MCAP message writer writes the bytes of the ``mcap`` package's writer."""

from __future__ import annotations

import io

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from sil.logs.mcap_writer import MessageWriter


def _write(cls: type[Writer], chunk_size: int, fast: bool = True) -> bytes:
    rng = np.random.default_rng(4)
    out = io.BytesIO()
    writer = cls(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    if isinstance(writer, MessageWriter):
        writer.fast = fast  # False: the package's own add_message (another mcap version)
    writer.start(profile="", library="test")
    schema = writer.register_schema("s", "jsonschema", b"{}")
    channels = [writer.register_channel(f"/c{i}", "json", schema) for i in range(4)]
    for k in range(3000):
        channel = channels[int(rng.integers(0, 4))]
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8))
        log_time = int(rng.integers(0, 10**12)) if k % 97 == 0 else 10**9 * k  # some out of order
        writer.add_message(channel, log_time, data, log_time + 5, k % 7)
        if k % 500 == 0:
            writer.flush()
    writer.finish()
    return out.getvalue()


def test_same_bytes_as_the_mcap_package_writer() -> None:
    for chunk_size in (1024, 1 << 20):
        fast = _write(MessageWriter, chunk_size)
        assert fast == _write(Writer, chunk_size), chunk_size
        assert _write(MessageWriter, chunk_size, fast=False) == fast
    probe = MessageWriter(io.BytesIO())
    assert probe.fast  # the fast path is the one exercised above, not the fallback
    messages = list(make_reader(io.BytesIO(fast)).iter_messages(log_time_order=False))
    assert len(messages) == 3000
    assert messages[5][2].sequence == 5 % 7
