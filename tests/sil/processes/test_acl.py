"""Zenoh access control for a run's roles (docs/zenoh-acl/, docs/remote-controllers.md,
"Access control (roles)"): the world, the hub, lets each identity of its credentials file do
only what its role needs, and drops the rest on its way in (ingress) or out (egress).

Every process runs from a copy of docs/zenoh-acl/ with the documented commands.  A run with the
ACL completes; then one run is attacked by separate processes that hold a role's credentials and
break one rule each, and a watcher with the ground station's credentials counts what reaches a
subscriber.  The attacked run is done twice: with the docs' world.json5, and with the same
file without its ``access_control`` block (the same user-password authentication), where every
attack must get through: so each test shows the ACL is what stopped it.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from sil_processes import Proc, Processes, unique_run_id, wait_until
from test_distributed import events_of, wait_for_ready

from sil.logs.reader import decode, read_log
from sil.logs.summary import flight_from_log
from sil.wire.transport import free_loopback_port

ROOT = Path(__file__).resolve().parents[3]
DOCS = ROOT / "docs" / "zenoh-acl"
CLIENT = Path(__file__).parents[1] / "acl_client.py"
ROLES = ("controller-1", "controller-2", "controller-3", "recorder", "gcs")
RUN = ("--case", "1", "--duration", "3", "--startup-timeout", "60")


# ---------------------------------------------------------------------------------- helpers
def docs_copy(where: Path, acl: bool = True) -> Path:
    """docs/zenoh-acl/ copied to ``where``; without ``acl``, its world.json5 keeps only the
    user-password authentication."""
    shutil.copytree(DOCS, where)
    if not acl:
        usrpwd = json.loads(zenoh.Config.from_file(str(where / "world.json5"))
                            .get_json("transport/auth/usrpwd"))
        plain = {"transport": {"auth": {"usrpwd": {
            key: usrpwd[key] for key in ("user", "password", "dictionary_file")}}}}
        (where / "world.json5").write_text(json.dumps(plain, indent=2))
    return where


def assert_every_tick_commanded(log: Path, n_uavs: int = 2, contested: bool = False) -> None:
    """Every UAV commanded at every tick of a complete 3 s run (``contested``: a claim was
    refused, so the run ended stopped, not completed)."""
    contents = read_log(log)
    assert not contents.truncated and contents.n_uavs == n_uavs
    clock = [decode(m).tick for m in contents.messages(["clock"])]
    assert clock == list(range(len(clock))) and len(clock) >= 59  # 3 s of 50 ms ticks
    for uav in range(1, n_uavs + 1):
        targets = [decode(m).tick for m in contents.messages([f"uav/{uav}/attitude_target"])]
        assert sorted(set(targets)) == clock, f"UAV {uav}"
    result, events = flight_from_log(log)
    assert result.completed is not contested, events


def unauthenticated(log: Path) -> list[str]:
    """The texts of the log's ``unauthenticated`` events (the world's and the recorder's)."""
    return [event.text for event in events_of(log) if event.kind == "unauthenticated"]


# ---------------------------------------------------------------------------------- configs
def test_docs_configs_are_valid_zenoh_configs() -> None:
    world = zenoh.Config.from_file(str(DOCS / "world.json5"))
    acl = json.loads(world.get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    subjects = {user for subject in acl["subjects"] for user in subject["usernames"]}
    pairs = set(DOCS.joinpath("credentials.txt").read_text().split())
    assert len(pairs) == len(ROLES)
    for role in ROLES:
        usrpwd = json.loads(zenoh.Config.from_file(str(DOCS / f"{role}.json5"))
                            .get_json("transport/auth/usrpwd"))
        assert usrpwd["user"] == role and f"{role}:{usrpwd['password']}" in pairs
        assert role in subjects
    rules = {rule["id"] for rule in acl["rules"]}
    linked = {rule for policy in acl["policies"] for rule in policy["rules"]}
    assert linked == rules  # no rule is left unused, none is misspelt
    # No identity may publish the world's bundles or declare a queryable.
    for rule in acl["rules"]:
        if "ingress" in rule["flows"] and "put" in rule["messages"]:
            assert all(key.startswith("sil/*/uav/") for key in rule["key_exprs"]), rule
        assert not {"declare_queryable", "reply"} & set(rule["messages"]) or \
            rule["flows"] == ["egress"], rule


# ---------------------------------------------------------------------------------- clean run
def test_documented_run_completes_with_the_acl(procs: Processes, run_id: str,
                                               tmp_path: Path) -> None:
    docs = docs_copy(tmp_path / "zenoh-acl")
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    log = tmp_path / "acl.mcap"

    def sil(name: str, *args: str) -> Proc:
        return procs.start(name, *args, cwd=docs)

    world = sil("world", "world", "--listen", endpoint, "--run-id", run_id, *RUN, "--uavs", "3",
                "--wait-for", "gcs", "--zenoh-config", "world.json5")
    wait_for_ready(world)
    others = [
        sil("recorder", "record", "--connect", endpoint, "--run", run_id, "--log", str(log),
            "--zenoh-config", "recorder.json5"),
        sil("gcs", "gcs", "--connect", endpoint, "--run", run_id, "--gcs",
            f"udpout:127.0.0.1:{free_loopback_port()}", "--zenoh-config", "gcs.json5"),
        *(sil(f"controller {uav}", "controller", "--uav", str(uav), "--connect", endpoint,
              "--run", run_id, "--zenoh-config", f"controller-{uav}.json5")
          for uav in (1, 2, 3)),
    ]
    assert world.wait(60) == 0, world.stderr()
    for proc in others:
        assert proc.wait(30) == 0, f"{proc.name}: {proc.stderr()}"
    assert_every_tick_commanded(log, n_uavs=3)
    assert unauthenticated(log) == []


# ---------------------------------------------------------------------------------- attacked
@dataclass
class AttackedRun:
    """What the attacked run left: exit statuses, stderr, the clients' reports, the log."""

    acl: bool
    status: dict[str, int]
    stderr: dict[str, str]
    reports: dict[str, dict]
    log: Path

    def reached(self, mark: str, key: str) -> int:
        """How many of ``mark``'s messages on ``key`` reached the watcher."""
        return int(self.reports["watcher"]["attacks"].get(f"{mark} {key}", 0))

    def sent(self, attacker: str, key: str) -> int:
        """How many messages the client ``attacker`` published on ``key``."""
        return int(self.reports[attacker]["sent"].get(key, 0))


def attack(procs: Processes, docs: Path, run_id: str, log: Path, acl: bool) -> AttackedRun:
    """Run a 2-UAV run from ``docs`` (a copy of docs/zenoh-acl/) under the four attacks.

    Parameters
    ----------
    procs : Processes
        Starts the processes (each in ``docs``) and kills what is left at teardown.
    docs : Path
        The configs, with or without the ACL block (``acl``).
    run_id : str
    log : Path
        Where the recorder writes.
    acl : bool
        Whether ``docs``' world.json5 has the ACL (only the order of two starts depends on it).
    """
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"

    def sil(name: str, *args: str) -> Proc:
        return procs.start(name, *args, cwd=docs)

    def client(name: str, config: str, *args: str) -> Proc:
        return procs.start_python(name, str(CLIENT), endpoint, run_id, config, *args, cwd=docs)

    def controller(name: str, uav: int, config: str) -> Proc:
        return sil(name, "controller", "--uav", str(uav), "--connect", endpoint, "--run", run_id,
                   "--zenoh-config", config)

    world = sil("world", "world", "--listen", endpoint, "--run-id", run_id, *RUN, "--uavs", "2",
                "--zenoh-config", "world.json5")
    wait_for_ready(world)
    clients = {
        "watcher": client("watcher", "gcs.json5", "--watch"),
        # (a) controller 1 commands UAV 2
        "as controller-1": client("as controller-1", "controller-1.json5",
                                  "--put", "uav/2/tick", "--mark", "controller-1"),
        # (b) the recorder commands UAV 1 and publishes world bundles
        "as recorder": client("as recorder", "recorder.json5", "--put", "uav/1/tick",
                              "--put", "world", "--mark", "recorder"),
        # (c) controller 2 publishes world bundles, (d) and answers claims and info queries
        "as controller-2": client("as controller-2", "controller-2.json5", "--put", "world",
                                  "--queryable", "claim/**", "--queryable", "info",
                                  "--mark", "controller-2"),
    }
    for proc in clients.values():
        assert wait_until(lambda p=proc: "ready" in p.stdout() or p.popen.poll() is not None,
                          30), proc.name
        assert "ready" in proc.stdout(), f"{proc.name}: {proc.stderr()}"
    # (a) controller 1's credentials claim UAV 2 before UAV 2's controller is there.
    impostor = controller("impostor", 2, "controller-1.json5")
    first = controller("controller 1", 1, "controller-1.json5")
    # UAV 2's own controller comes once the impostor has had its chance: its claim went
    # unanswered (it exited), or it was granted (its liveliness token is there).  Then the
    # recorder, without which the run does not start.
    watcher = clients["watcher"]
    assert wait_until(lambda: impostor.popen.poll() is not None
                      or "alive controller/2" in watcher.stdout(), 40), impostor.stderr()
    second = controller("controller 2", 2, "controller-2.json5")
    if not acl:  # refused at once (the impostor holds UAV 2), so before the run can start
        second.wait(30)
    recorder = sil("recorder", "record", "--connect", endpoint, "--run", run_id,
                   "--log", str(log), "--zenoh-config", "recorder.json5")
    procs_by_name = {"world": world, "recorder": recorder, "controller 1": first,
                     "controller 2": second, "impostor": impostor, **clients}
    status = {name: proc.wait(90 if name == "world" else 30)
              for name, proc in procs_by_name.items()}
    reports = {name: json.loads(proc.stdout().strip().splitlines()[-1])
               for name, proc in clients.items()}
    return AttackedRun(acl, status, {name: proc.stderr() for name, proc in procs_by_name.items()},
                       reports, log)


@pytest.fixture(scope="module", params=["acl", "no-acl"])
def attacked(request: pytest.FixtureRequest,
             tmp_path_factory: pytest.TempPathFactory) -> Iterator[AttackedRun]:
    """The attacked run, with the docs' world.json5 (``acl``) and without its ACL block."""
    acl = request.param == "acl"
    tmp = tmp_path_factory.mktemp(f"attacked-{request.param}")
    (tmp / "proc-output").mkdir()
    procs = Processes(tmp / "proc-output")
    run_id = unique_run_id(f"acl-{request.param}")
    procs.run_ids.append(run_id)
    try:
        yield attack(procs, docs_copy(tmp / "zenoh-acl", acl), run_id, tmp / "run.mcap", acl)
    finally:
        procs.cleanup()


def test_the_attacked_run_completes(attacked: AttackedRun) -> None:
    for name in ("recorder", "controller 1", "watcher", "as controller-1",
                 "as recorder", "as controller-2"):
        assert attacked.status[name] == 0, f"{name}: {attacked.stderr[name]}"
    # Without the ACL the impostor took UAV 2 and its own controller was refused: the world
    # cannot know which was the run's own, so the run fails, loudly (issue 22, 3).
    assert attacked.status["world"] == (0 if attacked.acl else 1), attacked.stderr["world"]
    contested = [e.text for e in events_of(attacked.log) if e.kind == "contested"]
    assert bool(contested) is not attacked.acl, contested
    assert_every_tick_commanded(attacked.log, contested=not attacked.acl)
    # The watcher was listening: it received the run's own bundles on every key attacked.
    genuine = attacked.reports["watcher"]["genuine"]
    assert min(genuine.get(key, 0) for key in ("world", "uav/1/tick", "uav/2/tick")) >= 59
    # Nothing failing authentication reached the world or the recorder: with the ACL, because
    # the world dropped it first; without, the HMAC tags caught it (and it was logged).
    assert (unauthenticated(attacked.log) == []) is attacked.acl
    assert ("failing authentication" in attacked.stderr["world"]) is not attacked.acl


def test_a_controller_cannot_fly_another_uav(attacked: AttackedRun) -> None:
    # (a) controller 1's credentials publishing UAV 2's ticks...
    assert attacked.sent("as controller-1", "uav/2/tick") > 0
    reached = attacked.reached("controller-1", "uav/2/tick")
    forged = "UAV 2 commands failing authentication" in attacked.stderr["world"]
    # ... and claiming UAV 2 (sil controller --uav 2 with controller-1.json5).
    impostor, rightful = attacked.stderr["impostor"], attacked.stderr["controller 2"]
    if attacked.acl:
        assert reached == 0 and not forged
        assert attacked.status["impostor"] == 2, impostor
        assert "no answer to the claim of UAV 2" in impostor  # the world never saw the query
        # ... and it is told why: the world is there (it answers info), the ACL denied the claim
        assert "the Zenoh ACL denies this session's claim" in impostor, impostor
        assert attacked.status["controller 2"] == 0, rightful  # and UAV 2's own one flew it
    else:
        assert reached > 0 and forged
        assert attacked.status["impostor"] == 0, impostor  # it was granted UAV 2 and flew it
        assert attacked.status["controller 2"] == 2
        assert "UAV 2 already has a controller" in rightful


def test_the_recorder_cannot_publish(attacked: AttackedRun) -> None:
    # (b) the recorder's credentials publishing UAV 1's ticks and world bundles.
    for key in ("uav/1/tick", "world"):
        assert attacked.sent("as recorder", key) > 0
        assert (attacked.reached("recorder", key) == 0) is attacked.acl, key
    forged = "UAV 1 commands failing authentication" in attacked.stderr["world"]
    assert forged is not attacked.acl


def test_a_controller_cannot_publish_world_bundles(attacked: AttackedRun) -> None:
    # (c) controller 2's credentials publishing world bundles: they would reach the watcher
    # and the controllers (which drop them: their state tag fails).
    assert attacked.sent("as controller-2", "world") > 0
    assert (attacked.reached("controller-2", "world") == 0) is attacked.acl
    dropped = "dropped world bundles: world unauthenticated" in attacked.stderr["controller 1"]
    assert dropped is not attacked.acl


def test_only_the_world_answers_queries(attacked: AttackedRun) -> None:
    # (d) controller 2's credentials declaring queryables on claim/** and info: without the
    # ACL they are given the claims and the recorder's info query (the world answers too).
    queries = attacked.reports["as controller-2"]["queries"]
    if attacked.acl:
        assert queries == {}
    else:
        assert min(queries.get(key, 0) for key in ("claim/1", "claim/2", "claim/recorder")) >= 1
        assert queries.get("info", 0) >= 1
