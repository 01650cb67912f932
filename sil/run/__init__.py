"""The run: the world and controller processes, their lockstep cores, the launcher that starts
them, the Zenoh transport, the protocol and messages between them, the run's specification, the
envelope, and the whole closed loop in one process (``sil run --inprocess``)."""
