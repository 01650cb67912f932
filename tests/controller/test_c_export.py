"""The MPC's constants written as C (:mod:`controller.c_export`), compiled with the plain-C core
(``controller/dense_qp_core.c``) by the machine's compiler: the same tick records, bit for bit,
as the library's native kernel, on the IMPC's TS and RS of Case 2."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import controller
from controller.attitude import AttitudeController
from controller.c_export import c_array, c_double, problem_c
from controller.dense_qp import FAILED, SOFTENED, SOLVED, UNCONSTRAINED, MpcKernel
from controller.registry import controller_named
from controller.tunings import get_tuning
from sil.experiment.scenario_files import load_case
from sil.simulation.companion import translational_limits

CORE = Path(controller.__file__).parent
#: Reads ticks of v (n_e doubles each) on stdin, writes each tick's record on stdout.
HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include "dense_qp_core.h"
#include "problem.h"
int main(void) {
    double v[4096], out[4096];
    while (fread(v, sizeof(double), (size_t)kernel.n_e, stdin) == (size_t)kernel.n_e) {
        dqp_mpc_tick(&kernel, v, out);
        fwrite(out, sizeof(double), (size_t)dqp_record_width(&kernel), stdout);
    }
    return 0;
}
"""


def _compiler() -> str:
    found = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if found is None:
        pytest.fail("no C compiler (cc): .ci/run installs one")
    return found


def _kernels() -> dict[str, MpcKernel]:
    scenario, tuning = load_case("2"), get_tuning("default")
    ts = controller_named("impc").translational(
        scenario.nominal, tuning, translational_limits(scenario, tuning), "active-set")
    rs = AttitudeController(scenario.nominal, tuning.rotational("impc"),
                            scenario.limits.attitude_limits())
    kernels = {"ts": ts.mpc.kernel, "rs": rs.mpc.kernel}
    assert all(k is not None for k in kernels.values())
    return kernels  # type: ignore[return-value]


def _compiled(tmp_path: Path, kernel: MpcKernel) -> Path:
    (tmp_path / "problem.h").write_text(problem_c(kernel, "kernel"))
    (tmp_path / "harness.c").write_text(HARNESS)
    program = tmp_path / "harness"
    subprocess.run([_compiler(), "-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math",
                    "-Wall", "-Werror", f"-I{CORE}", f"-I{tmp_path}", str(tmp_path / "harness.c"),
                    str(CORE / "dense_qp_core.c"), "-lm", "-o", str(program)],
                   check=True, capture_output=True, timeout=120)
    return program


@pytest.mark.parametrize("side", ["ts", "rs"])
def test_the_compiled_constants_tick_as_the_library_does(tmp_path: Path, side: str) -> None:
    kernel = _kernels()[side]
    rng = np.random.default_rng(11)
    # errors, bases and states from small to far beyond the bounds: every path of the tick
    V = rng.normal(size=(600, kernel.n_e)) * np.repeat([1e-3, 0.05, 0.5, 3.0, 20.0], 120)[:, None]
    expected = kernel.ticks(V).copy()
    done = subprocess.run([str(_compiled(tmp_path, kernel))], input=V.tobytes(),
                          capture_output=True, timeout=60, check=True)
    got = np.frombuffer(done.stdout, dtype=float).reshape(expected.shape)
    # every column but the last, the QP's wall time
    assert np.array_equal(got[:, :-1], expected[:, :-1], equal_nan=True)
    statuses = set(expected[:, kernel.n + 1].astype(int).tolist())
    assert {UNCONSTRAINED, SOLVED} <= statuses, statuses  # the QP did run
    if kernel.n_s:
        assert SOFTENED in statuses or FAILED in statuses, statuses


def test_doubles_are_written_with_their_bits() -> None:
    rng = np.random.default_rng(2)
    for value in [0.0, -0.0, 1e-310, 5e-324, 1.7976931348623157e308,
                  *rng.normal(size=200).tolist()]:
        assert float.fromhex(c_double(value)) == value
        assert np.signbit(float.fromhex(c_double(value))) == np.signbit(value)
    assert c_double(float("inf")) == "INFINITY" and c_double(-float("inf")) == "-INFINITY"
    with pytest.raises(ValueError, match="NaN"):
        c_double(float("nan"))
    assert c_array("a", np.zeros(0)) == "static double a[1] = {\n    0\n};\n"


def test_a_name_that_is_not_a_c_identifier_is_refused() -> None:
    with pytest.raises(ValueError, match="not a C identifier"):
        problem_c(_kernels()["rs"], "1bad name")
