"""Drive a 3-UAV formation's controller FMU of UAV 1 (neighbours 2 and 3) through bad inputs,
a wrong step size and a state save/restore, in FMPy; print one JSON object last.

Run as a program (``python controller_fmu_probe.py FMU DIR``) by test_controller_fmu.py, so that
a crash of the FMU would end this process, not pytest.  Every call's status is taken from
FMPy's call logger; the FMU's own messages are FMPy's printed ``[WARNING] ...`` lines.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
from controller_fmu_master import REFERENCE, STATE, TARGET, get_int, get_real, set_int, set_real
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

COMMANDS = ("thrust", "torque_roll", "torque_pitch", "torque_yaw")
STATUS = {"OK": 0, "WARNING": 1, "DISCARD": 2, "ERROR": 3, "FATAL": 4}


def main(path: Path, directory: Path) -> dict:
    md = read_model_description(str(path))
    calls: list[str] = []
    cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
    fmu = cls(guid=md.guid, unzipDirectory=extract(str(path), str(directory)),
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="probe",
              fmiCallLogger=calls.append)
    refs = {v.name: v.valueReference for v in md.modelVariables}
    dt = float(md.defaultExperiment.stepSize)
    fmu.instantiate()
    if cls is FMU3Slave:
        fmu.enterInitializationMode(startTime=0.0)
    else:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    state = np.zeros(12)
    state[:3] = [3.0, 1.732, 1.0]
    neighbours = {2: [0.1, 3.464, 1.0, 0.0, 0.0, 0.0], 3: [0.1, 0.1, 1.0, 0.0, 0.0, 0.0]}
    reference = [3.0, 2.0, 1.2, 0.0, 1.0, 0.2, 0.0]
    outputs = [refs[n] for n in (*TARGET, *COMMANDS, "u_c_x", "u_c_y", "u_c_z")]
    statuses = [refs["ts_status"], refs["rs_status"]]
    record: dict[str, dict] = {}
    n = 0

    def step(label: str, own: np.ndarray, nbrs: dict, present: dict, ref: list,
             h: float = dt) -> None:
        nonlocal n
        set_real(fmu, [refs[s] for s in STATE], own)
        set_real(fmu, [refs[s] for s in REFERENCE], np.array(ref))
        for j, values in nbrs.items():
            set_real(fmu, [refs[f"uav{j}_{s}"] for s in STATE[:6]], np.array(values))
        set_int(fmu, [refs[f"uav{j}_present"] for j in present], list(present.values()))
        calls.clear()
        try:
            fmu.doStep(currentCommunicationPoint=n * dt, communicationStepSize=h)
            error = ""
        except FMICallException as exc:
            error = str(exc)
        result = [c for c in calls if "DoStep" in c][-1].rsplit("-> ", 1)[-1]
        if not error:
            n += 1
        record[label] = {"status": STATUS.get(result, -1), "error": error,
                         "outputs": get_real(fmu, outputs).tolist(),
                         "statuses": get_int(fmu, statuses), "step": n}

    all_present = {2: 1, 3: 1}
    for k in range(5):  # a whole TS period, fine
        step(f"good{k}", state, neighbours, all_present, reference)
    bad_state = state.copy()
    bad_state[4] = math.nan
    step("nan_state", bad_state, neighbours, all_present, reference)  # a TS tick (step 5)
    step("after_nan_state", state, neighbours, all_present, reference)  # RS only
    for k in range(3):
        step(f"fill{k}", state, neighbours, all_present, reference)
    bad_neighbour = {**neighbours, 2: [*neighbours[2][:5], math.nan]}
    step("nan_neighbour", state, bad_neighbour, all_present, reference)  # TS tick (step 10)
    for k in range(4):
        step(f"fill_b{k}", state, neighbours, all_present, reference)
    absent = {**neighbours, 3: [math.nan] * 6}
    step("absent", state, absent, {2: 1, 3: 0}, reference)  # TS tick (step 15)
    for k in range(4):
        step(f"fill_c{k}", state, neighbours, all_present, reference)
    step("present_again", state, neighbours, all_present, reference)  # TS tick (step 20)
    for k in range(4):
        step(f"fill_d{k}", state, neighbours, all_present, reference)
    step("inf_reference", state, neighbours, all_present,
         [math.inf, *reference[1:]])  # TS tick (step 25)
    step("wrong_step", state, neighbours, all_present, reference, h=2.0 * dt)
    step("after_wrong_step", state, neighbours, all_present, reference)
    # state save/restore: the same ten steps from a saved state, in memory and serialized
    saved = fmu.getFMUState() if cls is FMU3Slave else fmu.getFMUstate()
    at = n
    moving = state.copy()
    runs = []
    for _ in range(3):
        n = at
        trace = []
        for k in range(10):
            moving[0] = 3.0 + 0.01 * k
            step("restore", moving, neighbours, all_present, reference)
            trace.append(record["restore"]["outputs"])
        runs.append(trace)
        if len(runs) == 1:
            (fmu.setFMUState if cls is FMU3Slave else fmu.setFMUstate)(saved)
        elif len(runs) == 2:
            blob = (fmu.serializeFMUState if cls is FMU3Slave else fmu.serializeFMUstate)(saved)
            restored = (fmu.deserializeFMUState if cls is FMU3Slave
                        else fmu.deSerializeFMUstate)(blob)
            (fmu.setFMUState if cls is FMU3Slave else fmu.setFMUstate)(restored)
    fmu.terminate()
    fmu.freeInstance()
    return {"record": record, "restore_runs": runs, "dt": dt}


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]), Path(sys.argv[2]))))
