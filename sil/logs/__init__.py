"""The flight log: the recorder process and the MCAP writer, reading a log back, what it says
(info, summary, reports), its figures, ``sil replay`` and ``sil replay --verify``."""
