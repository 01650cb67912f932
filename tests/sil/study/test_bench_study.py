"""``sil bench study`` runs, short, and prints each figure beside its target (whether the
targets are met is the benchmark's business, not this test's), and the one flight without
uncertainty for scale."""

from __future__ import annotations

import re

import pytest

from sil.study import bench_study


def test_the_study_benchmark_prints_its_figures_beside_their_targets(
        capsys: pytest.CaptureFixture) -> None:
    status = bench_study.main(["--samples", "4", "--scaling-samples", "4", "--duration", "1"])
    lines = capsys.readouterr().out.splitlines()
    assert status in (0, 1)
    assert lines[0].startswith("sil bench study (Case 2, 3 UAVs, IMPC, 1 s flights")
    calm = lines[2]  # the flight without uncertainty, for scale
    assert re.fullmatch(r"       the same flight without uncertainty: \d+\.\d{3} s wall, "
                        r"\d+\.\dx real time \(for scale: no target\)", calm), calm
    figures = [lines[1], *lines[3:]]
    assert len(figures) == 4
    for line, target in zip(figures, ("(target >= 100x)", "(target >= 1.8x)",
                                      "(target <= 2 %)", "(target <= 1)"), strict=True):
        assert re.match(r"  (OK  |MISS) ", line) and line.endswith(target), line
    assert re.search(r"\d+\.\dx real time", figures[0])
    assert re.search(r"1 worker \d+\.\d\d flights/s \(4 flights\), 2 workers \d+\.\d\d "
                     r"flights/s \(4 flights\)", figures[1])
    assert re.search(r"worker RSS over 4 flights: \d+\.\d -> \d+\.\d MiB", figures[3])
