"""A run streamed to ground stations: the ``--gcs`` options, the bridge they open, and
``sil gcs``, which follows a run over Zenoh until its world is gone."""

from __future__ import annotations

import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from sil.processes.run_input import RunInputError
from sil.wire.runspec import RunSpec

if TYPE_CHECKING:
    from sil.processes.gcs_bridge import GcsBridge

__all__ = ["GcsOptions", "follow_run", "open_gcs_bridge"]


@dataclass(frozen=True)
class GcsOptions:
    """Where and how a run is streamed as MAVLink telemetry.

    Attributes
    ----------
    endpoints : tuple of str
        ``udpout:HOST:PORT``, ``udpin:``, ``tcp:`` or ``tcpin:`` endpoints (``--gcs``).
    rate_hz : float
        Attitude and position messages per second (``--gcs-rate``).
    home : str
        ``LAT,LON,ALT``: the local origin on Earth (``--home``).
    signing_key_file : Path, optional
        ``--signing-key-file``: sign the stream, and take only signed messages from it.
    """

    endpoints: tuple[str, ...]
    rate_hz: float
    home: str
    signing_key_file: Path | None = None

    def child_args(self) -> list[str]:
        """These options as a ``sil gcs`` child process takes them."""
        out = [item for endpoint in self.endpoints for item in ("--gcs", endpoint)]
        signing = ([] if self.signing_key_file is None
                   else ["--signing-key-file", str(self.signing_key_file)])
        return [*out, "--gcs-rate", repr(self.rate_hz), "--home", self.home, *signing] \
            if out else []


def open_gcs_bridge(gcs: GcsOptions, spec: RunSpec) -> GcsBridge:
    """The bridge streaming the run ``spec`` to the ground stations of ``gcs``.

    Raises
    ------
    RunInputError
        An endpoint that does not parse or cannot be opened, or a bad home.
    """
    from bridge.gcs import GcsError, GcsTelemetry, Home
    from bridge.signing import SigningError, read_key_file
    from sil.processes.gcs_bridge import GcsBridge

    try:
        key = None if gcs.signing_key_file is None else read_key_file(gcs.signing_key_file)
        telemetry = GcsTelemetry(gcs.endpoints, spec.n_uavs,
                                 spec.tuning_object().translational_period_s, gcs.rate_hz,
                                 Home.parse(gcs.home), signing_key=key)
    except (GcsError, SigningError) as exc:
        raise RunInputError(str(exc)) from None
    return GcsBridge(telemetry, spec.n_uavs)


def follow_run(connect: str, run_id: str, gcs: GcsOptions,
               zenoh_config: Path | None = None, grant_file: Path | None = None) -> int:
    """Stream the run ``run_id`` served at ``connect`` to ``gcs`` until its world is gone,
    Ctrl-C or SIGTERM (from the moment it streams, SIGTERM ends the follow; the handler stays,
    the process ends with it).  ``grant_file``: the grant its world wrote for it
    (``sil run``'s own stream), instead of a claim on the network.

    Returns
    -------
    int
        0.

    Raises
    ------
    RunInputError
        No session to ``connect``, no such run there, no observer role granted, or a bad
        ground-station endpoint.
    """
    import zenoh

    from sil.processes.stop_signals import StopRequest, request_stop_on
    from sil.wire.authentication import (
        GrantError,
        ObserverGrant,
        claim_observer_role,
        take_grant,
    )
    from sil.wire.transport import Keys, TransportError, open_session

    try:
        session = open_session("client", connect=[connect], config_file=zenoh_config)
    except TransportError as exc:
        raise RunInputError(str(exc)) from None
    keys = Keys(run_id)
    try:
        if grant_file is not None:  # sil run's own: its grant and configuration from the world
            try:
                answer = take_grant(grant_file)
                spec, grant = RunSpec.from_json(answer["spec"]), ObserverGrant.from_reply(answer)
            except (GrantError, KeyError, TypeError, ValueError) as exc:
                raise RunInputError(f"the gcs grant: {exc}") from None
        else:
            replies = [r.ok for r in session.get(f"{keys.root}/info", timeout=10.0) if r.ok]
            if not replies:
                raise RunInputError(f"run {run_id} not found at {connect}")
            spec = RunSpec.from_json(bytes(replies[0].payload))
            try:
                grant = claim_observer_role(session, keys, "observer/gcs")
            except RuntimeError as exc:
                raise RunInputError(str(exc)) from None
        bridge = open_gcs_bridge(gcs, spec)
        gone = StopRequest()

        def on_world(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                gone.set()

        watch = session.liveliness().declare_subscriber(keys.alive("world"), on_world,
                                                         history=True)
        bridge.subscribe(session, keys, grant)
        token = session.liveliness().declare_token(keys.alive("gcs"))
        request_stop_on(gone, (signal.SIGTERM,))
        try:
            while not gone.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            token.undeclare()
            watch.undeclare()
            drops = bridge.telemetry.drops
            bridge.close()
            if drops:
                counts = ", ".join(f"{why} {n}" for why, n in sorted(drops.items()))
                print(f"sil gcs: MAVLink messages refused: {counts}", file=sys.stderr)
    finally:
        session.close()
    return 0
