"""The experiment: scenarios (true plant, disturbances, start points, bounds, formation and
reference) and the packaged scenario files.
"""
