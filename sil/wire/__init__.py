"""What crosses between processes and into logs: the message schema, payloads, topics, transport,
authentication, the run's specification and the flight's result types.
"""
