"""Exit statuses of a run's processes that the ``sil run`` supervisor tells apart."""

__all__ = ["EXIT_LOG_FAILED", "EXIT_PROCESS_DIED"]

#: ``sil record`` could not write the log on (the disk full: the log then ends complete where
#: it filled, with a ``disk_full`` event); the world flies on unrecorded.
EXIT_LOG_FAILED = 4
#: ``sil run`` when a process of the run died (the world or the recorder killed, the recorder
#: failing); the line before the summary says which and how.
EXIT_PROCESS_DIED = 3
