"""Studies that fly many runs to answer one question: how the controllers fare over a grid of
tunings (:mod:`sil.study.tuning_map`), and how robust they are over hundreds of draws of the
uncertainty, flown on a Dask cluster (:mod:`sil.study.engine`, reported by
:mod:`sil.study.report`)."""
