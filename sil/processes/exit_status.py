"""Exit statuses of a run's processes that the ``sil run`` supervisor tells apart."""

__all__ = ["EXIT_LOG_FAILED"]

#: ``sil record`` could not write the log on (the disk full: the log then ends complete where
#: it filled, with a ``disk_full`` event); the world flies on unrecorded.
EXIT_LOG_FAILED = 4
