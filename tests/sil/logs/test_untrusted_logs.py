"""A log file is untrusted input (issue 22, finding 5): every size it declares is bounded before
it is read, and what is not a regular file is refused before it is opened for reading.

The crafted logs are real MCAP files, written record by record with the ``mcap`` package's
record classes so that each can lie where the test needs it to (a chunk's declared size, a
record's length, the number of channels); the FIFO is a real one (``os.mkfifo``).  The ``sil
compare`` test flies real, short runs of a scenario whose first impulse comes early.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import struct
import time
import tracemalloc
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import lz4.frame
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from sil_processes import outcome_on_a_fifo

from sil.experiment.scenario_files import SCENARIO_DIR
from sil.logs import reader
from sil.logs.reader import LogError, read_log
from sil.logs.recording import LOG_FORMAT

MAGIC = b"\x89MCAP0\r\n"
GIB = 1 << 30
#: What reading a crafted log may allocate at its peak (the bombs inflate to 1 GiB).
PEAK_BYTES = 64 << 20
#: About 1 MiB of zeros: 116 508 empty records of opcode 0 (9 bytes of framing each).
ZEROS = 9 * 116_508


def sil(*argv: str) -> tuple[int, str, str]:
    """``sil ARGV`` in this process: exit status, stdout, stderr."""
    from sil.cli.commands import run_command

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = run_command(list(argv))
    return status, out.getvalue(), err.getvalue()


def one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def crafted_log(records: list[McapRecord], finished: bool = True,
                summary: list[McapRecord] = ()) -> tuple[bytes, dict[str, int]]:
    """An MCAP file of ``records`` after a header and formation-sil metadata (and, when
    ``finished``, a data end, a summary of ``summary``, indexes and statistics, and a footer);
    and the offset of each record by type name (the first of each)."""
    b = RecordBuilder()
    b.write(MAGIC)
    Header(profile="", library="formation-sil/crafted").write(b)
    offsets: dict[str, int] = {}
    index: list[McapRecord] = []
    ours = Metadata(name="formation-sil", metadata={"format": LOG_FORMAT, "n_uavs": "1"})
    for record in (ours, *records):
        offset = b.count
        record.write(b)
        length = b.count - offset
        offsets.setdefault(type(record).__name__, offset)
        if isinstance(record, Chunk):
            index.append(ChunkIndex(
                chunk_length=length, chunk_start_offset=offset, compression=record.compression,
                compressed_size=len(record.data), message_end_time=record.message_end_time,
                message_index_length=0, message_index_offsets={},
                message_start_time=record.message_start_time,
                uncompressed_size=record.uncompressed_size))
        elif isinstance(record, Metadata):
            index.append(MetadataIndex(offset=offset, length=length, name=record.name))
        elif isinstance(record, Attachment):
            index.append(AttachmentIndex(
                offset=offset, length=length, log_time=record.log_time,
                create_time=record.create_time, data_size=len(record.data), name=record.name,
                media_type=record.media_type))
    if finished:
        DataEnd(data_section_crc=0).write(b)
        summary_start = b.count
        chunks = sum(isinstance(r, ChunkIndex) for r in index)
        statistics = Statistics(
            attachment_count=0, channel_count=sum(isinstance(r, Channel) for r in summary),
            channel_message_counts={}, chunk_count=chunks, message_count=0,
            message_end_time=0, message_start_time=0, metadata_count=1,
            schema_count=sum(isinstance(r, Schema) for r in summary))
        for record in (*summary, statistics, *index):
            record.write(b)
        Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0).write(b)
        b.write(MAGIC)
    return b.end(), offsets


def measured(action: Callable[[], Any]) -> tuple[Any, float, int]:
    """What ``action`` returned or raised, how long it took [s] and its peak allocation [B]."""
    tracemalloc.start()
    started = time.perf_counter()
    try:
        try:
            outcome: Any = action()
        except LogError as exc:
            outcome = exc
        return outcome, time.perf_counter() - started, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


# ------------------------------------------------------------------------- not a regular file
def test_a_fifo_is_refused_not_waited_on(tmp_path: Path) -> None:
    """A FIFO given to ``sil info``, ``replay --verify`` or ``plot`` used to block in
    ``open()`` until something wrote to it."""
    fifo = tmp_path / "run.mcap"
    os.mkfifo(fifo)
    raised = outcome_on_a_fifo(read_log, fifo, "read_log")
    assert isinstance(raised, LogError), raised
    assert str(raised) == f"cannot read {fifo}: not a regular file (a FIFO)"
    for argv in (["info"], ["replay", "--verify"], ["plot", "--out", str(tmp_path / "p")]):
        status, _, err = sil(*argv, str(fifo))
        assert status == 2 and "not a regular file (a FIFO)" in one_line(err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


# ---------------------------------------------------------------------------------- chunks
def zeros_in_pieces(size: int) -> Iterator[bytes]:
    piece = bytes(min(size, 4 << 20))
    for _ in range(size // len(piece)):
        yield piece


def zstd_bomb(size: int, content_size: bool) -> bytes:
    """A zstd frame of ``size`` zero bytes (its header saying so when ``content_size``)."""
    compressor = zstandard.ZstdCompressor(level=1, write_content_size=content_size)
    stream = compressor.compressobj(size=size if content_size else -1)
    return b"".join(stream.compress(zeros) for zeros in zeros_in_pieces(size)) + stream.flush()


def lz4_bomb(size: int) -> bytes:
    """An lz4 frame of ``size`` zero bytes."""
    compressor = lz4.frame.LZ4FrameCompressor(block_size=lz4.frame.BLOCKSIZE_MAX4MB)
    return (compressor.begin() + b"".join(map(compressor.compress, zeros_in_pieces(size)))
            + compressor.flush())


@pytest.fixture(scope="module")
def bombs() -> dict[str, tuple[str, bytes]]:
    """Compressed chunk data that inflates to 1 GiB (about 30 KB of zstd, 4 MB of lz4), and to
    :data:`ZEROS` zeros (a chunk within the bounds that holds no record)."""
    return {
        "zstd": ("zstd", zstd_bomb(GIB, content_size=False)),
        "zstd-sized": ("zstd", zstd_bomb(GIB, content_size=True)),
        "lz4": ("lz4", lz4_bomb(GIB)),
        "zeros": ("zstd", zstd_bomb(ZEROS, content_size=False)),
    }


#: (bomb, its declared uncompressed size, its CRC, what the warning says).  The bombs' CRCs
#: are wrong (not 0, which means "none"): the old reader inflated them and only then called
#: them corrupt.  The chunk of zeros has its true CRC: the old reader parsed it as 116 508
#: empty records of an unknown opcode, and read nothing, without a warning.
BOMBS = {
    "zstd-declared-1GiB": ("zstd", GIB, 1, f"declares {GIB} bytes, more than "),
    "zstd-framed-1GiB-declared-4KiB": ("zstd-sized", 4096, 1,
                                       "inflates past its declared 4096 bytes"),
    "lz4-declared-1GiB": ("lz4", GIB, 1, f"declares {GIB} bytes, more than "),
    "lz4-declared-4KiB": ("lz4", 4096, 1, "inflates past its declared 4096 bytes"),
    "zeros-declared-1MiB": ("zeros", ZEROS, zlib.crc32(bytes(ZEROS)),
                            "holds a record of opcode 0x00"),
}


@pytest.mark.parametrize("finished", [True, False], ids=["finished", "cut"])
@pytest.mark.parametrize("name", list(BOMBS))
def test_a_decompression_bomb_chunk_is_corrupt_before_it_inflates(
        tmp_path: Path, bombs: dict[str, tuple[str, bytes]], name: str, finished: bool) -> None:
    """A chunk whose data inflates to 1 GiB, whether its record says so (the bound is checked
    before decompressing) or says 4 KiB (decompression stops at the declared size), and a
    chunk of zeros: corrupt, skipped with a warning, without inflating it; a finished log or
    a cut one."""
    bomb, declared, crc, why = BOMBS[name]
    compression, data = bombs[bomb]
    chunk = Chunk(compression=compression, data=data, message_start_time=0,
                  message_end_time=10**9, uncompressed_crc=crc, uncompressed_size=declared)
    content, offsets = crafted_log([chunk], finished=finished)
    path = tmp_path / "bomb.mcap"
    path.write_bytes(content)

    def read() -> tuple[Any, list[Any]]:
        contents = read_log(path)
        return contents, list(contents.messages())

    outcome, elapsed, peak = measured(read)
    assert peak < PEAK_BYTES, f"reading the bomb allocated {peak / 2**20:.0f} MiB"
    assert elapsed < 2.0, elapsed
    contents, messages = outcome
    assert messages == [] and contents.corrupt_chunks == [offsets["Chunk"]]
    (warning, *_) = contents.warnings
    assert "chunk 1 of 1" in warning and "is corrupt" in warning, contents.warnings
    assert why in warning, warning


# --------------------------------------------------------------------------------- records
def test_a_record_longer_than_the_bound_is_refused_before_it_is_read(tmp_path: Path) -> None:
    """An attachment whose record and data lengths say 3 GiB in a file of a few hundred
    bytes: the reader used to ask the file for 3 GiB, allocating them."""
    attachment = Attachment(create_time=0, log_time=0, name="scenario.toml",
                            media_type="application/toml", data=b"x" * 16)
    for finished in (True, False):
        content, offsets = crafted_log([attachment], finished=finished)
        data = bytearray(content)
        at = offsets["Attachment"]
        data_length = at + 9 + 8 + 8 + 4 + len("scenario.toml") + 4 + len("application/toml")
        data[at + 1:at + 9] = struct.pack("<Q", 3 * GIB + 100)
        data[data_length:data_length + 8] = struct.pack("<Q", 3 * GIB)
        path = tmp_path / f"long-record-{finished}.mcap"
        path.write_bytes(bytes(data))
        outcome, elapsed, peak = measured(lambda path=path: read_log(path))
        assert peak < PEAK_BYTES, f"read_log allocated {peak / 2**20:.0f} MiB"
        assert elapsed < 1.0, elapsed
        assert isinstance(outcome, LogError), outcome
        assert str(path) in str(outcome) and "\n" not in str(outcome)
        assert "bytes" in str(outcome) and "at most" in str(outcome), outcome


# -------------------------------------------------------------------------------- channels
@pytest.mark.parametrize("finished", [True, False], ids=["finished", "cut"])
def test_a_log_of_65000_channels_is_refused_fast(tmp_path: Path, finished: bool) -> None:
    """65 000 channels took ``sil info`` 48 s (most of it drawing their table); a run has at
    most :data:`sil.logs.reader.MAX_CHANNELS`."""
    schema = Schema(id=1, data=b"", encoding="protobuf", name="sil.Clock")
    channels = [Channel(id=k, topic=f"/junk/{k}", message_encoding="protobuf", metadata={},
                        schema_id=1) for k in range(1, 65_001)]
    content, _ = crafted_log([schema, *channels], finished=finished,
                             summary=[schema, *channels])
    path = tmp_path / "channels.mcap"
    path.write_bytes(content)
    outcome, elapsed, _ = measured(lambda: read_log(path))
    assert isinstance(outcome, LogError), outcome
    assert str(outcome) == (f"{path} is not a formation-sil flight log: it holds more than "
                            f"{reader.MAX_CHANNELS} channels")
    assert elapsed < 1.0, elapsed
    status, _, err = sil("info", str(path))
    assert status == 2 and f"more than {reader.MAX_CHANNELS} channels" in one_line(err)


# ------------------------------------------------------------------------------ sil compare
def early_impulse_scenario(directory: Path) -> Path:
    """Case 2 with its first impulse at 0.5 s (to 0.7 s) instead of 13 s."""
    text = (SCENARIO_DIR / "case2.toml").read_text()
    text = text.replace("start_s = 13.0\nend_s = 14.0", "start_s = 0.5\nend_s = 0.7")
    assert "start_s = 0.5" in text
    path = directory / "early.toml"
    path.write_text(text)
    return path


def test_compare_a_log_that_ends_before_an_impulse(tmp_path: Path) -> None:
    """``sil compare`` of a log that ends before an impulse with one that flies through it
    (issue 22: a 2 s and a 20 s Case 2 log raised IndexError): the short log's impulse
    metrics are "-", in either order, with ``--per-uav`` too."""
    scenario = early_impulse_scenario(tmp_path)
    short, long = tmp_path / "short.mcap", tmp_path / "long.mcap"
    for path, duration in ((short, "0.3"), (long, "1.2")):
        status, _, err = sil("run", "--inprocess", "--scenario", str(scenario), "--duration",
                             duration, "--log", str(path))
        assert status == 0, err
    for logs in ((short, long), (long, short)):
        status, out, err = sil("compare", "--per-uav", *map(str, logs))
        assert status == 0, err
        assert "Traceback" not in err
        rows = [line for line in out.splitlines() if "0.5 s: peak deviation m" in line]
        assert len(rows) == 1, out
        cells = [cell.strip() for cell in rows[0].split("│")[2:4]]
        short_cell, long_cell = cells if logs[0] == short else cells[::-1]
        assert short_cell == "-" and long_cell not in ("", "-"), rows
        assert "0.5 s, UAV 3" in out
        assert "not reached" in out  # the footnote says what "-" means
    status, out, err = sil("compare", "--json", str(short), str(long))
    assert status == 0, err
    assert [len(r["impulses"]) for r in json.loads(out)] == [0, 1]


# ------------------------------------------------------------------------ within the bounds
def test_a_log_of_255_uavs_is_within_every_bound(tmp_path: Path) -> None:
    """The bounds leave the largest real logs alone: 255 UAVs in a rigid grid (the most a run
    has; its ``/formation/distances`` is a 2 MB message whose chunk compresses 115 to 1) read
    back complete, without a warning."""
    from controller.consensus import formation_offsets
    from sil.logs.recording import FlightRecorder
    from sil.wire.messages import Clock, VehicleState

    n, ticks = 255, 6
    offsets = formation_offsets("grid", n, 2.0)
    path = tmp_path / "big.mcap"
    with FlightRecorder(path, metadata={}, n_uavs=n, formation_offsets_m=offsets) as rec:
        for k in range(ticks):
            t = k * 50_000_000
            rec.write("clock", t, Clock(tick=k, time_s=k * 0.05).SerializeToString())
            for i in range(1, n + 1):
                x, y, _ = offsets[i - 1]
                state = VehicleState(tick=k, uav=i, time_s=k * 0.05, x=x + 0.01 * k, y=y, z=1.0)
                rec.write(f"uav/{i}/state", t, state.SerializeToString())
    contents = read_log(path)
    assert contents.warnings == [] and contents.corrupt_chunks == []
    assert contents.n_uavs == n and len(contents.channels) <= reader.MAX_CHANNELS
    distances = [len(m.data) for m in contents.messages(["/formation/distances"])]
    assert len(distances) == ticks and max(distances) > 1 << 20
