"""The simulation, free of sockets: the world and controller cores, the fleet, envelope, ground,
ArduCopter rules, timeliness and the one-process closed loop.
"""
