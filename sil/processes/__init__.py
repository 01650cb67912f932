"""The processes of a run, each a thin shell around a core: world, controller, recorder, replayer,
GCS bridge, JSON physics, supervisor and launcher.
"""
