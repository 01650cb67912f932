"""Controllers on other hosts: a network namespace joined by a veth pair, Zenoh user-password
authentication and mutual TLS passed with ``--zenoh-config`` (docs/remote-controllers.md)."""

from __future__ import annotations

import json
import os
import random
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from sil_processes import WORK_DIR

from sil.cli.parser import build_parser
from sil.logs.reader import decode, read_log
from sil.logs.summary import flight_from_log
from sil.wire.transport import free_loopback_port

ROOT = Path(__file__).resolve().parents[3]
DOCS = ROOT / "docs" / "zenoh-auth"
REFUSED_WITHIN_S = 15.0  # the client's connect timeout is 10 s


# ---------------------------------------------------------------------------------- processes
@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[bytes]
    out: Path
    err: Path

    def wait(self, timeout: float) -> int:
        return self.popen.wait(timeout=timeout)

    @property
    def alive(self) -> bool:
        return self.popen.poll() is None

    def stderr_lines(self) -> list[str]:
        return [line for line in self.err.read_text().splitlines() if line.strip()]

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(line.startswith("ready ") for line in self.out.read_text().splitlines()):
                return
            if not self.alive:
                break
            time.sleep(0.05)
        raise AssertionError(f"{self.name} not ready: {self.err.read_text()[-2000:]}")


class Procs:
    """``python -m sil.cli ...`` children; whatever is left is killed at the end of the test."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.items = tmp, []

    def start(self, name: str, *args: str, netns: str | None = None,
              cwd: Path = ROOT) -> Proc:
        prefix = ["ip", "netns", "exec", netns] if netns else []
        slug = name.replace(" ", "-")
        out, err = self.tmp / f"{slug}.out", self.tmp / f"{slug}.err"
        with open(out, "wb") as stdout, open(err, "wb") as stderr:
            popen = subprocess.Popen(
                [*prefix, sys.executable, "-m", "sil.cli", *args],
                stdin=subprocess.DEVNULL, stdout=stdout, stderr=stderr, cwd=cwd,
                env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True,
            )
        proc = Proc(name, popen, out, err)
        self.items.append(proc)
        return proc

    def kill_all(self) -> None:
        for proc in self.items:
            if proc.alive:
                os.killpg(proc.popen.pid, signal.SIGKILL)
            proc.popen.wait(timeout=10)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    manager = Procs(tmp_path)
    try:
        yield manager
    finally:
        manager.kill_all()


def assert_refused(proc: Proc) -> None:
    """Could not connect: exit 2 and one line on stderr, within the connect timeout."""
    status = proc.wait(REFUSED_WITHIN_S + 5.0)
    lines = proc.stderr_lines()
    assert status == 2, lines
    assert len(lines) == 1 and lines[0].startswith("sil controller: error:"), lines


# ---------------------------------------------------------------------------------- namespace
@dataclass(frozen=True)
class Netns:
    name: str
    root_ip: str  # the root namespace's end of the veth pair
    ns_ip: str


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)


@pytest.fixture(scope="module")
def netns() -> Iterator[Netns]:
    """A network namespace reached from the root namespace through a /30 veth pair."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (effective uid is not 0)")
    if shutil.which("ip") is None:
        pytest.skip("iproute2 is not installed (no `ip` command)")
    tag = secrets.token_hex(3)
    name, host_if, ns_if = f"siltest-{tag}", f"vsil{tag}a", f"vsil{tag}b"
    made = _ip("netns", "add", name)
    if made.returncode != 0:
        pytest.skip(f"`ip netns add` failed: {made.stderr.strip()}")
    try:
        used = _ip("-4", "-o", "addr", "show").stdout
        subnets = [f"10.231.{a}.{b}" for a in range(256) for b in range(0, 256, 4)]
        base = next(s for s in random.sample(subnets, 64) if f"{s.rsplit('.', 1)[0]}." not in used)
        prefix, last = base.rsplit(".", 1)
        root_ip, ns_ip = f"{prefix}.{int(last) + 1}", f"{prefix}.{int(last) + 2}"
        steps = [
            ("link", "add", host_if, "type", "veth", "peer", "name", ns_if),
            ("link", "set", ns_if, "netns", name),
            ("addr", "add", f"{root_ip}/30", "dev", host_if),
            ("link", "set", host_if, "up"),
            ("netns", "exec", name, "ip", "addr", "add", f"{ns_ip}/30", "dev", ns_if),
            ("netns", "exec", name, "ip", "link", "set", ns_if, "up"),
            ("netns", "exec", name, "ip", "link", "set", "lo", "up"),
        ]
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                pytest.skip(f"`ip {' '.join(step)}` failed: {done.stderr.strip()}")
        yield Netns(name, root_ip, ns_ip)
    finally:
        _ip("link", "del", host_if)
        _ip("netns", "del", name)


def free_port_on(address: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((address, 0))
        return int(probe.getsockname()[1])


def run_id(what: str) -> str:
    return f"remote-{what}-{secrets.token_hex(3)}"


def assert_every_tick_commanded(log: Path, uav: int) -> None:
    contents = read_log(log)
    assert not contents.truncated and contents.n_uavs == 2
    clock = [decode(m).tick for m in contents.messages(["clock"])]
    targets = [decode(m).tick for m in contents.messages([f"uav/{uav}/attitude_target"])]
    assert clock == list(range(len(clock))) and len(clock) >= 59  # 3 s of 50 ms ticks
    assert sorted(set(targets)) == clock
    result, events = flight_from_log(log)
    assert result.completed, events


# ---------------------------------------------------------------------------------- tests: netns
def test_controller_in_another_network_namespace(
    netns: Netns, procs: Procs, tmp_path: Path
) -> None:
    endpoint = f"tcp/{netns.root_ip}:{free_port_on(netns.root_ip)}"
    rid, log = run_id("netns"), tmp_path / "netns.mcap"
    world = procs.start("world", "world", "--listen", endpoint, "--run-id", rid, "--case", "1",
                        "--uavs", "2", "--duration", "3", "--startup-timeout", "40")
    world.wait_ready()
    recorder = procs.start("recorder", "record", "--connect", endpoint, "--run", rid,
                           "--log", str(log))
    procs.start("controller 1", "controller", "--uav", "1", "--connect", endpoint, "--run", rid)
    remote = procs.start("controller 2", "controller", "--uav", "2", "--connect", endpoint,
                         "--run", rid, netns=netns.name)
    assert world.wait(60) == 0, world.stderr_lines()
    assert recorder.wait(30) == 0, recorder.stderr_lines()
    remote.wait(30)
    assert_every_tick_commanded(log, uav=2)


def test_world_listens_only_on_loopback_by_default(netns: Netns, procs: Procs) -> None:
    assert build_parser().parse_args(["world"]).listen == "tcp/127.0.0.1:7447"
    port = free_loopback_port()
    rid = run_id("loopback")
    world = procs.start("world", "world", "--listen", f"tcp/127.0.0.1:{port}", "--run-id", rid,
                        "--case", "1", "--uavs", "1", "--duration", "1", "--no-recorder",
                        "--startup-timeout", "40")
    world.wait_ready()
    started = time.monotonic()
    outsider = procs.start("controller netns", "controller", "--uav", "1", "--connect",
                           f"tcp/{netns.root_ip}:{port}", "--run", rid, netns=netns.name)
    assert_refused(outsider)
    assert time.monotonic() - started < REFUSED_WITHIN_S
    assert world.alive
    local = procs.start("controller local", "controller", "--uav", "1", "--connect",
                        f"tcp/127.0.0.1:{port}", "--run", rid)
    assert world.wait(60) == 0, world.stderr_lines()
    assert local.wait(30) in (0, 3)


def test_mutual_tls_across_the_veth(netns: Netns, procs: Procs, tmp_path: Path) -> None:
    # The world runs inside the namespace (only lo and the veth there), so it may listen on
    # the wildcard address: controller 1 reaches it through the veth, controller 2 on lo.
    certs = make_certs(tmp_path / "pki", netns.ns_ip)
    world_cfg, client_cfg = tls_configs(tmp_path, certs)
    port = random.randint(20000, 60000)  # a fresh namespace: nothing else listens there
    rid = run_id("tls-netns")
    world = procs.start("world", "world", "--listen", f"tls/0.0.0.0:{port}", "--run-id", rid,
                        "--case", "1", "--uavs", "2", "--duration", "2", "--no-recorder",
                        "--startup-timeout", "40", "--zenoh-config", str(world_cfg),
                        netns=netns.name)
    world.wait_ready()
    for uav, address, ns in ((1, netns.ns_ip, None), (2, "127.0.0.1", netns.name)):
        procs.start(f"controller {uav}", "controller", "--uav", str(uav), "--connect",
                    f"tls/{address}:{port}", "--run", rid, "--zenoh-config", str(client_cfg),
                    netns=ns)
    assert world.wait(60) == 0, world.stderr_lines()


# ---------------------------------------------------------------------------------- configs
def usrpwd_config(path: Path, user: str, password: str, dictionary: Path | None = None) -> Path:
    usrpwd: dict[str, str] = {"user": user, "password": password}
    if dictionary is not None:
        usrpwd["dictionary_file"] = str(dictionary.resolve())
    path.write_text(json.dumps({"transport": {"auth": {"usrpwd": usrpwd}}}, indent=2))
    return path


def make_certs(where: Path, *addresses: str) -> dict[str, Path]:
    """A throw-away CA, the world's certificate (for ``addresses``) and a client certificate."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    where.mkdir(parents=True)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]

    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=where, check=True, capture_output=True)

    openssl("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
            "-subj", "/CN=sil-test-ca", "-addext", "basicConstraints=critical,CA:TRUE",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    sans = ",".join(["DNS:localhost", *(f"IP:{a}" for a in ("127.0.0.1", *addresses))])
    (where / "ext.cnf").write_text(
        f"subjectAltName={sans}\nbasicConstraints=critical,CA:FALSE\n"
        "keyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    for name in ("world", "client"):
        openssl("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr",
                "-subj", f"/CN={name}")
        openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile", "ext.cnf")
    return {f.name: f.resolve() for f in where.iterdir()}


def tls_configs(tmp: Path, certs: dict[str, Path]) -> tuple[Path, Path]:
    """The world's and the clients' mutual-TLS configs (as docs/zenoh-auth/mtls-*.json5)."""
    listen = {"listen_private_key": str(certs["world.key"]),
              "listen_certificate": str(certs["world.pem"])}
    connect = {"connect_private_key": str(certs["client.key"]),
               "connect_certificate": str(certs["client.pem"])}
    paths = []
    for name, keys in (("mtls-world", listen), ("mtls-client", connect)):
        tls = {"root_ca_certificate": str(certs["ca.pem"]), "enable_mtls": True, **keys}
        path = tmp / f"{name}.json5"
        path.write_text(json.dumps({"transport": {"link": {"tls": tls}}}, indent=2))
        paths.append(path)
    return paths[0], paths[1]


# ---------------------------------------------------------------------------------- tests: auth
def test_docs_examples_are_valid_zenoh_configs() -> None:
    for path in sorted(DOCS.glob("*.json5")):
        zenoh.Config.from_file(str(path))
    pairs = set(DOCS.joinpath("credentials.txt").read_text().split())
    for role in ("controller", "recorder"):
        usrpwd = json.loads(zenoh.Config.from_file(str(DOCS / f"{role}.json5"))
                            .get_json("transport/auth/usrpwd"))
        assert f"{usrpwd['user']}:{usrpwd['password']}" in pairs


def test_user_password_run_completes(tmp_path: Path) -> None:
    dictionary = tmp_path / "credentials.txt"
    dictionary.write_text("world:world-secret\n")
    # One file serves every process of `sil run`: the world checks the dictionary, the
    # controllers, the recorder and the progress client present world:world-secret.
    config = usrpwd_config(tmp_path / "run.json5", "world", "world-secret", dictionary)
    log = tmp_path / "auth.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "sil.cli", "run", "--uavs", "2", "--case", "1", "--duration", "2",
         "--zenoh-config", str(config), "--run-id", run_id("usrpwd"), "--log", str(log),
         "--json"],
        capture_output=True, text=True, timeout=90, cwd=WORK_DIR,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1])["completed"]


def test_mutual_tls_run_completes(tmp_path: Path) -> None:
    certs = make_certs(tmp_path / "pki")
    world_cfg, client_cfg = tls_configs(tmp_path, certs)
    # `sil run` gives one file to every child: merge the listening and connecting keys.
    merged = json.loads(world_cfg.read_text())
    merged["transport"]["link"]["tls"].update(
        json.loads(client_cfg.read_text())["transport"]["link"]["tls"])
    config = tmp_path / "mtls-run.json5"
    config.write_text(json.dumps(merged))
    done = subprocess.run(
        [sys.executable, "-m", "sil.cli", "run", "--uavs", "2", "--case", "1", "--duration", "2",
         "--listen", f"tls/127.0.0.1:{free_loopback_port()}", "--zenoh-config", str(config),
         "--run-id", run_id("mtls"), "--log", str(tmp_path / "mtls.mcap"), "--json"],
        capture_output=True, text=True, timeout=90, cwd=WORK_DIR,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1])["completed"]


def test_wrong_credentials_are_refused_while_the_world_waits(
    procs: Procs, tmp_path: Path
) -> None:
    # The docs' example files, copied as they are and used from their own directory (their
    # paths are relative to the process's current directory).
    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs)
    certs = make_certs(tmp_path / "pki")
    tls_world, tls_client = tls_configs(tmp_path, certs)
    bad = usrpwd_config(tmp_path / "bad.json5", "controller", "not-the-password")
    no_cert = tmp_path / "no-cert.json5"
    no_cert.write_text(json.dumps(
        {"transport": {"link": {"tls": {"root_ca_certificate": str(certs["ca.pem"])}}}}))
    tcp, tls = f"tcp/127.0.0.1:{free_loopback_port()}", f"tls/127.0.0.1:{free_loopback_port()}"
    rid_pw, rid_tls = run_id("pw"), run_id("tls")
    common = ("--case", "1", "--uavs", "1", "--duration", "1", "--startup-timeout", "45")
    world_pw = procs.start("world pw", "world", "--listen", tcp, "--run-id", rid_pw, *common,
                           "--zenoh-config", "world.json5", cwd=docs)
    world_tls = procs.start("world tls", "world", "--listen", tls, "--run-id", rid_tls, *common,
                            "--no-recorder", "--zenoh-config", str(tls_world))
    world_pw.wait_ready()
    world_tls.wait_ready()

    def controller(name: str, endpoint: str, rid: str, *config: str, cwd: Path = ROOT) -> Proc:
        return procs.start(name, "controller", "--uav", "1", "--connect", endpoint, "--run", rid,
                           *config, cwd=cwd)

    started = time.monotonic()
    refused = [
        controller("wrong password", tcp, rid_pw, "--zenoh-config", str(bad)),
        controller("no credentials", tcp, rid_pw),
        controller("no client certificate", tls, rid_tls, "--zenoh-config", str(no_cert)),
    ]
    for proc in refused:
        assert_refused(proc)
    assert time.monotonic() - started < REFUSED_WITHIN_S
    assert world_pw.alive and world_tls.alive
    log = tmp_path / "pw.mcap"
    recorder = procs.start("recorder", "record", "--connect", tcp, "--run", rid_pw,
                           "--log", str(log), "--zenoh-config", "recorder.json5", cwd=docs)
    controller("controller pw", tcp, rid_pw, "--zenoh-config", "controller.json5", cwd=docs)
    controller("controller tls", tls, rid_tls, "--zenoh-config", str(tls_client))
    assert world_pw.wait(60) == 0, world_pw.stderr_lines()
    assert world_tls.wait(60) == 0, world_tls.stderr_lines()
    assert recorder.wait(30) == 0, recorder.stderr_lines()
    assert flight_from_log(log)[0].completed
