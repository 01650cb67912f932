"""Writing a flight log in a process of its own, beside the flight (the machine's other core).

A :class:`~sil.logs.tick_log.TickOrderedLog` written in the flight's thread costs the flight
what the recorder does per message (parsing, the Foxglove views, JSON, the MCAP records,
compression): about half a flight again.  :class:`LogProcess` takes a log that has started (its
file created, its metadata written: every error of a log that cannot start is raised where it
was opened), forks, and from then on the child writes it.  The flight's side only queues each
message and hands each tick's calls over a pipe, about 20 µs a tick; the child makes the very
same :meth:`~sil.logs.tick_log.TickOrderedLog.add` and
:meth:`~sil.logs.tick_log.TickOrderedLog.flush_before` calls in the same order, so the file is
byte for byte the one the flight's thread would have written.

How it ends:

- :meth:`LogProcess.close` hands over what is left, and waits until the child has ended the
  file (its summary and footer written) and exited;
- the flight's process killed (``kill -9``, a crash): the child sees the pipe end and ends the
  file complete with what it was handed (every tick the flight finished);
- Ctrl-C or SIGTERM reach the child too (one process group): it ignores them and ends the file
  when the flight's side closes it, or dies;
- the child killed: the file is readable up to its last complete chunk (as any killed
  recorder's); the next call raises :class:`~sil.logs.recording.RecordingError`;
- an error of the child (a full disk: :class:`~sil.logs.recording.DiskFullError`, the log then
  ended complete where it filled) is raised by the flight's next :meth:`LogProcess.flush_before`
  (a tick or two later than the write that failed) and the child writes nothing more.

Where the process cannot fork, the log is written in the caller's thread as before.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import gc
import os
import pickle
import select
import signal
import struct
from collections.abc import Iterable
from typing import Any

from sil.logs.recording import RecordingError
from sil.logs.tick_log import TickOrderedLog
from sil.wire.topics import Publication

__all__ = ["LogProcess"]

#: ``(tick, topic, payload)``: one :meth:`TickOrderedLog.add` call.
_Add = tuple[int, str, bytes]
_LENGTH = struct.Struct("<I")
#: The pipe's size asked for (Linux's ``F_SETPIPE_SZ``): about 600 ticks of 3 UAVs in flight.
_PIPE_BYTES = 1 << 20
_F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)
#: What the child reports: ("error", exception) when a call failed, ("closed", None) at its end.
_ERROR, _CLOSED = "error", "closed"


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _read_exactly(file: Any, size: int) -> bytes | None:
    """``size`` bytes of ``file``, or None at its end (a frame cut short is its end too)."""
    data = file.read(size)
    return data if len(data) == size else None


def _frames(fd: int) -> Any:
    """The pickled frames written to the pipe ``fd``, until its writer closes it (or dies)."""
    with os.fdopen(fd, "rb", buffering=_PIPE_BYTES) as pipe:
        while (head := _read_exactly(pipe, _LENGTH.size)) is not None:
            body = _read_exactly(pipe, _LENGTH.unpack(head)[0])
            if body is None:
                return
            yield pickle.loads(body)


def _report(fd: int, kind: str, what: Any) -> None:
    try:
        data = pickle.dumps((kind, what))
    except Exception:  # an exception that does not pickle: its type and text
        data = pickle.dumps((kind, RuntimeError(f"{type(what).__name__}: {what}")))
    with contextlib.suppress(OSError):
        _write_all(fd, _LENGTH.pack(len(data)) + data)


def _serve(log: TickOrderedLog, calls: int, reports: int) -> None:
    """The child: replay the flight's calls on ``log`` until the pipe ends, then end the log."""
    failed = False
    for adds, flush_tick in _frames(calls):
        if failed:
            continue  # the log stopped at its error: the rest is read and dropped
        try:
            for tick, topic, payload in adds:
                log.add(tick, topic, payload)
            if flush_tick is not None:
                log.flush_before(flush_tick)
        except Exception as exc:  # said to the flight, which stops; nothing more is written
            failed = True
            _report(reports, _ERROR, exc)
    try:
        log.close()
    except Exception as exc:
        _report(reports, _ERROR, exc)
    _report(reports, _CLOSED, None)


class LogProcess:
    """A started flight log, written from now on by a forked child process.

    Same calls as :class:`~sil.logs.tick_log.TickOrderedLog` (:meth:`add`,
    :meth:`flush_before`, :meth:`close`); the messages reach the child once per
    :meth:`flush_before`.

    Parameters
    ----------
    log : TickOrderedLog
        A log that has started and that nothing has been added to yet; it belongs to the child
        from now on (this process lets go of its file).

    Attributes
    ----------
    pid : int
        The writer process's id (0 when the log is written in this process, or once
        :meth:`close` has reaped it).
    writer_cpu_s : float
        CPU seconds (user + system) the child spent, known once :meth:`close` returned (0 when
        the log was written in this process).
    """

    def __init__(self, log: TickOrderedLog) -> None:
        self.path = log.recorder.path
        self.writer_cpu_s = 0.0
        self._adds: list[_Add] = []
        self._local: TickOrderedLog | None = None
        self._calls = -1
        self.pid = 0
        try:
            calls_r, calls_w = os.pipe()
            reports_r, reports_w = os.pipe()
        except OSError:
            self._local = log
            return
        for fd in (calls_r, calls_w, reports_r, reports_w):
            os.set_inheritable(fd, False)
        with contextlib.suppress(OSError):
            fcntl.fcntl(calls_w, _F_SETPIPE_SZ, _PIPE_BYTES)
        try:
            pid = os.fork()
        except OSError:
            for fd in (calls_r, calls_w, reports_r, reports_w):
                os.close(fd)
            self._local = log
            return
        if pid == 0:  # the child: it never returns from here
            code = 1
            try:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_IGN)
                gc.freeze()  # the flight's objects, copied: never walked by this child's GC
                os.close(calls_w)
                os.close(reports_r)
                _serve(log, calls_r, reports_w)
                code = 0
            finally:
                os._exit(code)
        os.close(calls_r)
        os.close(reports_w)
        log.recorder.detach()
        self.pid, self._calls, self._reports = pid, calls_w, reports_r
        self._report_bytes = b""

    # ------------------------------------------------------------------ the TickOrderedLog calls

    def add(self, tick: int, topic: str, payload: bytes) -> None:
        """Queue a message of ``tick`` (see :meth:`TickOrderedLog.add`); dropped once the log
        is closed or stopped at an error, as there."""
        if self._local is not None:
            self._local.add(tick, topic, payload)
        elif self._calls >= 0:
            self._adds.append((tick, topic, bytes(payload)))

    def flush_before(self, tick: int) -> None:
        """Hand the queued messages to the child, which writes every tick older than ``tick``.

        Raises
        ------
        RecordingError
            The child could not write (a full disk: :class:`~sil.logs.recording.DiskFullError`,
            the log ended complete), or died.
        ValueError
            The child was handed a message it refused (see :meth:`FlightRecorder.write`).
        """
        if self._local is not None:
            self._local.flush_before(tick)
        elif self._calls >= 0:
            self._send(tick)
            self._raise_reported(block=False)

    def add_tick(self, tick: int, publications: Iterable[Publication]) -> None:
        """Every publication of ``tick`` (:meth:`add`), then the ticks before the next one
        written (:meth:`flush_before`): what a flight's sink does once a tick.

        Raises
        ------
        RecordingError, ValueError
            As :meth:`flush_before`.
        """
        for pub in publications:
            self.add(tick, pub.topic, pub.payload)
        self.flush_before(tick + 1)

    def close(self) -> None:
        """Hand over what is left and wait until the child has ended the file and exited
        (idempotent).

        Raises
        ------
        RecordingError
            The child could not end the file, or died first.
        """
        if self._local is not None:
            self._local.close()
            return
        if self.pid == 0:
            return
        try:
            if self._calls >= 0:
                with contextlib.suppress(RecordingError):  # the child's own word comes below
                    self._send(None)
            self._end_calls()
            reports = self._raise_reported(block=True)
        finally:
            self._reap()
        if _CLOSED not in reports:
            raise RecordingError(f"cannot write the flight log {self.path}: its writer process "
                                 "died before ending it")

    @property
    def closed(self) -> bool:
        """Whether the log takes no more messages: :meth:`close` was called, or the child
        stopped at an error."""
        return self._local.recorder.closed if self._local is not None else self._calls < 0

    # ------------------------------------------------------------------ internals

    def _end_calls(self) -> None:
        """Close the pipe to the child: at its end, the child ends the log."""
        self._adds = []
        if self._calls >= 0:
            os.close(self._calls)
            self._calls = -1

    def _send(self, flush_tick: int | None) -> None:
        """One frame to the child.  A frame cut short (an interrupt in the middle of the write)
        ends the pipe there: the child drops the cut frame and ends the log."""
        data = pickle.dumps((self._adds, flush_tick), protocol=pickle.HIGHEST_PROTOCOL)
        self._adds = []
        try:
            _write_all(self._calls, _LENGTH.pack(len(data)) + data)
        except BaseException as exc:
            self._end_calls()  # nothing can follow a frame cut short
            if not isinstance(exc, OSError):
                raise
            if exc.errno != errno.EPIPE:
                raise RecordingError(f"cannot write the flight log {self.path}: "
                                     f"{exc.strerror}") from exc
            self._raise_reported(block=True)
            raise RecordingError(f"cannot write the flight log {self.path}: its writer "
                                 "process died") from None

    def _raise_reported(self, block: bool) -> list[str]:
        """Read what the child reported (all of it, until it exits, when ``block``); raise its
        first error, after which the child is handed nothing more.  Returns the kinds read."""
        while block or select.select([self._reports], [], [], 0)[0]:
            chunk = os.read(self._reports, 65536)
            if not chunk:
                break
            self._report_bytes += chunk
        kinds: list[str] = []
        error: BaseException | None = None
        while len(self._report_bytes) >= _LENGTH.size:
            end = _LENGTH.size + _LENGTH.unpack_from(self._report_bytes)[0]
            if len(self._report_bytes) < end:
                break
            kind, what = pickle.loads(self._report_bytes[_LENGTH.size:end])
            self._report_bytes = self._report_bytes[end:]
            kinds.append(kind)
            if kind == _ERROR and error is None:
                error = what
        if error is not None:
            self._end_calls()
            raise error
        return kinds

    def _reap(self) -> None:
        """Wait for the child to exit; its CPU time to :attr:`writer_cpu_s`."""
        with contextlib.suppress(OSError):
            os.close(self._reports)
        try:
            usage = os.wait4(self.pid, 0)[2]
        except ChildProcessError:
            usage = None
        self.pid = 0
        if usage is not None:
            self.writer_cpu_s = usage.ru_utime + usage.ru_stime
