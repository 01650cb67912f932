"""Space held on disk beyond a log's end, so that a full disk still ends with a complete log.

A flight log is written chunk by chunk; its summary and footer come last.  When the disk fills,
the write that fails is some chunk's, and without room for the rest the file can only be read
as truncated.  Databases keep a reserve for that; here it is the file's own: after every chunk
the blocks of the next ``size`` bytes past the end are allocated (``fallocate`` with
``FALLOC_FL_KEEP_SIZE``, so the file does not grow and a reader never sees them).  When that
allocation fails, the disk is full *now*, while everything still to be written — the event
that says so, the last chunk, the summary, the footer — fits in what is held.

Where the file system cannot allocate ahead (``EOPNOTSUPP``), nothing is held: a full disk then
ends the log at its last complete chunk, read with a warning (:mod:`sil.logs.reader`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os

__all__ = ["DiskReserve"]

_FALLOC_FL_KEEP_SIZE = 0x01


def _fallocate() -> ctypes._CFuncPtr | None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        function = libc.fallocate
    except (OSError, AttributeError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    function.restype = ctypes.c_int
    return function


_FALLOCATE = _fallocate()


class DiskReserve:
    """The blocks past the end of an open file, held for its ending.

    Parameters
    ----------
    fileno : int
        The file's descriptor.
    """

    def __init__(self, fileno: int) -> None:
        self.fileno = fileno
        #: Whether the file system holds space ahead (else :meth:`hold` always succeeds).
        self.supported = _FALLOCATE is not None

    def hold(self, end: int, size: int) -> bool:
        """Hold ``size`` bytes after offset ``end``; ``False`` when the disk has not got them.

        Raises
        ------
        OSError
            Any other failure of the allocation (an I/O error).
        """
        if not self.supported or _FALLOCATE is None:
            return True
        if _FALLOCATE(self.fileno, _FALLOC_FL_KEEP_SIZE, end, size) == 0:
            return True
        code = ctypes.get_errno()
        if code == errno.ENOSPC or code == errno.EDQUOT:
            return False
        if code in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            self.supported = False  # this file system cannot: nothing is held
            return True
        raise OSError(code, os.strerror(code))
