"""Studies that fly many runs to answer one question: how the controllers fare over a grid of
tunings (:mod:`sil.study.tuning_map`)."""
