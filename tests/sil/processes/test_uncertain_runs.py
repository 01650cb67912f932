"""A seeded uncertain run flies the same log in one process and distributed (issue 25).

The world draws the plants and the wind, each controller its sensor noise and its links: the
distributed world gets the run's uncertainty as the flags it was started with, its controllers
as the run's configuration; every payload of the two logs is the same, byte for byte.
"""

from __future__ import annotations

import re
from pathlib import Path

from sil_processes import Processes
from test_distributed import payloads_by_topic

from sil.logs.reader import read_log
from sil.wire.runspec import RunSpec

UNCERTAIN = ("--seed", "3", "--mismatch", "0.2", "--wind",
             "mean_m_s=2:0:0,w20_m_s=5,altitude_m=2", "--noise",
             "position_std_m=0.01,velocity_std_m_s=0.02", "--link-delay", "2",
             "--link-loss", "0.1")


def _comparable(log_path: Path) -> dict[str, list[tuple[int, bytes]]]:
    return {topic: seq for topic, seq in payloads_by_topic(log_path).items()
            if not re.fullmatch(r"/uav/[0-9]+/timing", topic)}


def test_a_seeded_uncertain_run_is_the_same_in_process_and_distributed(
        procs: Processes, run_id: str, tmp_path: Path) -> None:
    common = ("run", "--uavs", "3", "--case", "2", "--duration", "2", "--json", "--run-id",
              run_id, *UNCERTAIN)
    logs = {name: tmp_path / f"{name}.mcap" for name in ("distributed", "inprocess", "nominal")}
    runs = [procs.start("distributed", *common, "--log", str(logs["distributed"])),
            procs.start("inprocess", *common, "--log", str(logs["inprocess"]), "--inprocess")]
    for proc in runs:
        assert proc.wait(120) == 0, proc.stderr()
    nominal = procs.run("nominal", "run", "--uavs", "3", "--case", "2", "--duration", "2",
                        "--run-id", run_id, "--inprocess", "--log", str(logs["nominal"]),
                        timeout_s=120)
    assert nominal.popen.returncode == 0, nominal.stderr()

    distributed, inprocess = _comparable(logs["distributed"]), _comparable(logs["inprocess"])
    assert set(distributed) == set(inprocess)
    for topic in sorted(distributed):
        assert distributed[topic] == inprocess[topic], f"{topic} differs"
    # the uncertainty flew: the states are not the nominal flight's
    assert distributed["/uav/1/state"][1:] != _comparable(logs["nominal"])["/uav/1/state"][1:]
    spec = RunSpec.from_json(read_log(logs["distributed"]).metadata["spec"]["json"])
    assert spec.uncertainty == {
        "seed": 3, "mismatch": dict.fromkeys(("mass", "arm_length", "inertia",
                                               "rotor_inertia"), 0.2),
        "wind": {"mean_m_s": [2.0, 0.0, 0.0], "w20_m_s": 5.0, "altitude_m": 2.0},
        "noise": {"position_std_m": 0.01, "velocity_std_m_s": 0.02},
        "link": {"delay_ticks": 2, "loss_probability": 0.1}}
