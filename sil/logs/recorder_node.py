"""The recorder process (``sil record``): everything under ``sil/<run>/**`` into one MCAP file.

Like ``ros2 bag record``, it is just another subscriber.  Bundles (:mod:`sil.run.messages`) are
recorded as the topics they carry.  It finalises the file when the run
ends, on SIGINT or SIGTERM, and leaves a file readable up to its last chunk if it is killed.
"""

from __future__ import annotations

import queue
import re
import signal
import sys
import threading
from collections.abc import Callable, Mapping
from pathlib import Path

import zenoh

from sil.logs.recording import FlightRecorder
from sil.logs.tick_log import TickOrderedLog
from sil.run.messages import RunEvent
from sil.run.protocol import split_bundle, split_state_batch
from sil.run.runspec import RunSpec
from sil.run.transport import Keys, open_session, unpack_tick

__all__ = ["RecorderNode", "open_run_log"]

_CONTROLLER_KEY = re.compile(r"uav/[0-9]+/tick")


def open_run_log(
    path: Path, spec: RunSpec, metadata: Mapping[str, Mapping[str, str]]
) -> TickOrderedLog:
    """The flight log of a run: recorder with metadata, the scenario attached, tick ordering."""
    scenario = spec.scenario()
    tuning = spec.tuning_object()
    offsets = scenario.formation(spec.n_uavs).offsets_m
    records = {
        **metadata,
        "scenario": {
            "name": scenario.name,
            "source": spec.scenario_source,
            "duration_s": repr(spec.duration_s or scenario.duration_s),
        },
        "controller": {
            "kind": spec.controller,
            "tuning": spec.tuning,
            "solver": spec.solver,
            "n_uavs": str(spec.n_uavs),
            "realtime_factor": "" if spec.realtime_factor is None else repr(spec.realtime_factor),
        },
        "tuning": {key: repr(value) for key, value in vars(tuning).items() if key != "smc"},
        "spec": {"json": spec.to_json()},
    }
    recorder = FlightRecorder(
        path,
        metadata=records,
        attachments={"scenario.toml": spec.scenario_toml.encode()},
        n_uavs=spec.n_uavs,
        formation_offsets_m=offsets,
        max_thrust_n=scenario.plant.max_thrust_n,
    )
    return TickOrderedLog(recorder, tuning.translational_period_s)


class RecorderNode:
    """Record run ``run_id`` reachable at ``connect`` into ``path``.

    Parameters
    ----------
    path : Path
        The MCAP file to write.
    connect : list of str
        Zenoh endpoints of the world.
    run_id : str
    metadata : mapping
        Extra metadata records (command line, versions, git revision).
    zenoh_config : Path, optional
    say : callable
    """

    def __init__(
        self,
        path: Path,
        connect: list[str],
        run_id: str,
        metadata: Mapping[str, Mapping[str, str]],
        zenoh_config: Path | None = None,
        say: Callable[[str], None] | None = None,
    ) -> None:
        self.path, self.connect, self.keys = path, connect, Keys(run_id)
        self.metadata, self.zenoh_config = metadata, zenoh_config
        self._say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self._inbox: queue.SimpleQueue[tuple[str, int, bytes] | None] = queue.SimpleQueue()
        self._stop = threading.Event()

    def request_stop(self) -> None:
        """Finalise the file and exit."""
        self._stop.set()
        self._inbox.put(None)

    def _spec(self, session: zenoh.Session) -> RunSpec:
        for _ in range(100):
            for reply in session.get(f"{self.keys.root}/info", timeout=5.0):
                if reply.ok is not None:
                    return RunSpec.from_json(bytes(reply.ok.payload))
            if self._stop.wait(0.1):
                break
        raise RuntimeError(f"run {self.keys.run_id} not found at {self.connect}")

    def run(self) -> int:
        """Record until the run's end event (0), or a signal (130)."""
        session = open_session("client", connect=self.connect, config_file=self.zenoh_config)
        try:
            spec = self._spec(session)
            log = open_run_log(self.path, spec, self.metadata)
            try:
                return self._record(session, log)
            finally:
                log.close()
        finally:
            session.close()

    def _record(self, session: zenoh.Session, log: TickOrderedLog) -> int:
        keys = self.keys

        def on_sample(sample: zenoh.Sample) -> None:
            key = keys.relative(str(sample.key_expr))
            if key == "world" or _CONTROLLER_KEY.fullmatch(key):
                try:
                    parts = split_bundle(bytes(sample.payload))
                except Exception:  # not a bundle (protobuf raises DecodeError): not recorded
                    return
                for part in parts:
                    self._inbox.put(part)
                return
            tick, _ = unpack_tick(bytes(sample.attachment) if sample.attachment else None)
            self._inbox.put((key, tick, bytes(sample.payload)))

        def on_world(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                self._inbox.put(("world-lost", -1, b""))

        subscriber = session.declare_subscriber(keys.everything, on_sample)
        world = session.liveliness().declare_subscriber(keys.alive("world"), on_world, history=True)
        token = session.liveliness().declare_token(keys.alive("recorder"))
        last_tick = 0
        try:
            while True:
                item = self._inbox.get()
                if item is None:
                    return 130
                topic, tick, payload = item
                if topic == "world-lost":
                    self._say("sil record: the world is gone; closing the log")
                    return 3
                if tick < 0:
                    continue  # not a run message (no tick attachment)
                if topic == "clock":
                    # Tick k is written once the clock of k + 2 is here, not k + 1: a controller's
                    # bundle, forwarded by the world, may arrive after the world's own next
                    # clock (two sources, no order between them), but not after the one after,
                    # since the world waited for that controller's next bundle in between.
                    log.flush_before(tick - 1)
                last_tick = max(last_tick, tick)
                self._add(log, tick, topic, payload)
                if topic == "event" and RunEvent.FromString(payload).kind == "end":
                    self._drain_stragglers(log)
                    return 0
        finally:
            subscriber.undeclare()
            world.undeclare()
            log.close()
            token.undeclare()


    @staticmethod
    def _add(log: TickOrderedLog, tick: int, topic: str, payload: bytes) -> None:
        """Queue one message; a state batch is logged as one state channel per UAV."""
        if topic == "states":
            for uav, state in split_state_batch(payload):
                log.add(tick, f"uav/{uav}/state", state)
            return
        log.add(tick, topic, payload)

    def _drain_stragglers(self, log: TickOrderedLog, quiet_s: float = 0.3) -> None:
        """After the end event, take what is still on its way (from other publishers)."""
        while True:
            try:
                item = self._inbox.get(timeout=quiet_s)
            except queue.Empty:
                return
            if item is None:
                return
            topic, tick, payload = item
            if tick >= 0 and topic not in ("world-lost",):
                self._add(log, tick, topic, payload)


def install_stop_handlers(node: RecorderNode) -> None:
    """SIGINT and SIGTERM finalise the log."""

    def handler(signum: int, frame: object) -> None:
        node.request_stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
