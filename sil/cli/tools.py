"""``sil fmu``, ``sil analyze`` and ``sil bench``: the plant, the paper's analysis, benchmarks."""

from __future__ import annotations

import argparse
import json
import math
import sys
import zipfile
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from sil.cli.common import UsageError, check_log_path, ensure_plant, working

__all__ = ["cmd_analyze", "cmd_bench", "cmd_fmu", "cmd_tuning_map", "print_analysis"]


def cmd_fmu(args: argparse.Namespace) -> int:
    from fmu.build import build_fmu

    if args.fmu_command == "build":
        path = build_fmu(force=args.force, fmi_version=args.fmi)
        print(path)
        return 0
    if args.fmu_command == "export-controller":
        return _export_controller(args)
    if args.fmu_command == "export-system":
        return _export_system(args)
    if args.fmu_command == "run-system":
        return _run_system(args)
    if args.path is not None and args.fmi is not None:
        raise UsageError("give PATH or --fmi, not both (--fmi picks the built FMU; a PATH's own "
                         "fmiVersion says which it is)")
    path = args.path if args.path is not None else ensure_plant(f"sil fmu {args.fmu_command}",
                                                                args.fmi or 2)
    if not Path(path).is_file():
        raise UsageError(f"no such FMU file: {path}")
    _check_is_fmu(Path(path))
    if args.fmu_command == "validate":
        problems = _validate(Path(path))
        for problem in problems:
            print(problem)
        print(f"{path}: {'valid' if not problems else f'{len(problems)} problem(s)'}")
        return 0 if not problems else 1
    from rich.console import Console
    from rich.table import Table

    from fmu.info import describe_fmu

    table = Table(title=str(path))
    for column in ("name", "causality", "variability", "unit", "start", "description"):
        table.add_column(column)
    for row in describe_fmu(path):
        table.add_row(*(str(row.get(c, "") if row.get(c) is not None else "") for c in (
            "name", "causality", "variability", "unit", "start", "description")))
    Console().print(table)
    return 0


def _validate(path: Path) -> list[str]:
    """FMPy's validation; for the plant, ours too (a controller FMU is no plant)."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu as fmpy_validate

    from fmu.build import MODEL_IDENTIFIER
    from fmu.validation import validate_fmu

    md = read_model_description(str(path), validate=False)
    if md.coSimulation is not None and md.coSimulation.modelIdentifier == MODEL_IDENTIFIER:
        return validate_fmu(path)
    return list(fmpy_validate(str(path)))


def _check_out(out: Path, suffix: str, what: str) -> None:
    if out.suffix != suffix:
        raise UsageError(f"--out {out}: {what} ends in {suffix}")
    if out.is_dir():
        raise UsageError(f"--out {out} is a directory")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: no such directory {out.parent}")


def _export_controller(args: argparse.Namespace) -> int:
    """``sil fmu export-controller``: the FMU of one UAV's controller; prints its path."""
    from sil.simulation.controller_export import export_controller

    _check_out(args.out, ".fmu", "an FMU file")
    return _exported(args.out, lambda: export_controller(
        args.case, args.uav, args.controller, args.tuning, args.out, args.uavs, args.fmi))


def _export_system(args: argparse.Namespace) -> int:
    """``sil fmu export-system``: the formation's SSP archive; prints its path."""
    from sil.simulation.system_export import export_system

    _check_out(args.out, ".ssp", "an SSP archive")
    return _exported(args.out, lambda: export_system(
        args.case, args.uavs, args.controller, args.tuning, args.out, args.duration,
        args.substeps))


def _exported(out: Path, export: Any) -> int:
    """Run ``export()``; print the path it wrote.  Bad options are usage errors (2), a C
    compiler that fails is an error of this machine (1), each in one line."""
    from fmu.build import FmuBuildError

    try:
        path = export()
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    except OSError as exc:
        raise UsageError(f"--out {out}: {exc.strerror or exc}") from exc
    except FmuBuildError as exc:
        print(f"sil fmu: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 1
    print(path)
    return 0


def _run_system(args: argparse.Namespace) -> int:
    """``sil fmu run-system``: fly the archive with our master, log it, print its summary."""
    from fmu.ssp import SspError
    from fmu.ssp_master import SystemRunError
    from sil.logs.metadata import run_metadata
    from sil.processes.system_log import log_system_run

    if not args.system.is_file():
        raise UsageError(f"no such SSP archive: {args.system}")
    if args.substeps is not None and args.substeps > 1000:
        raise UsageError(f"--substeps {args.substeps}: choose 1..1000")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration {args.duration:g}: a flight lasts more than 0 s")
    if args.engine == "libcosim" and args.order != "jacobi":
        raise UsageError("--engine libcosim: libcosim's fixed-step algorithm is Jacobi "
                         "(give --order jacobi)")
    check_log_path(args.log, args.force)
    metadata = run_metadata(["sil", *sys.argv[1:]])
    try:
        return log_system_run(args.system, args.log, args.order, args.substeps, args.engine,
                              args.duration, metadata, args.json)
    except (ValueError, SspError) as exc:
        raise UsageError(str(exc)) from exc
    except SystemRunError as exc:
        print(f"sil fmu run-system: error: {exc}", file=sys.stderr)
        return 1


def _check_is_fmu(path: Path) -> None:
    """An FMU is a zip archive with a ``modelDescription.xml``: anything else is a usage error."""
    try:
        with zipfile.ZipFile(path) as archive:
            if "modelDescription.xml" not in archive.namelist():
                raise UsageError(f"{path} is not an FMU (no modelDescription.xml inside)")
    except zipfile.BadZipFile:
        raise UsageError(f"{path} is not an FMU (not a zip archive)") from None
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None


def cmd_analyze(args: argparse.Namespace) -> int:
    from controller.analysis import analyze
    from controller.tunings import get_tuning
    from sil.logs.plots import plot_poles

    report = analyze(get_tuning(args.tuning))
    if args.plot is not None:  # files only when asked
        try:
            plot_poles(report, args.plot)
        except OSError as exc:
            raise UsageError(f"cannot write {args.plot}: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps(report, default=_json_default))
    else:
        print_analysis(report)
    if args.plot is not None:
        print(f"sil analyze: wrote {args.plot}", file=sys.stderr)
    return 0


def _json_default(value: object) -> object:
    if isinstance(value, complex):
        return [value.real, value.imag]
    if hasattr(value, "tolist"):
        return value.tolist()  # type: ignore[union-attr]
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "fmu":
        from sil.bench import bench_fmu

        return bench_fmu.main(args.options)
    if args.what == "run":
        from sil.bench import bench_run

        return bench_run.main(args.options)
    if args.what == "study":
        from sil.study import bench_study

        return bench_study.main(args.options)
    from sil.bench import bench_controller

    return bench_controller.main(args.options)


def print_analysis(report: dict[str, Any], console: Console | None = None) -> None:
    """Print Table 1 (ours beside the paper's) and Figure 10's spectral radii, two tables that
    fit an 80-column terminal."""
    console = console or Console()
    rows = [(sub, kind, report[sub][kind]) for sub in ("ts", "rs") for kind in ("rmpc", "impc")]
    table = Table(title=f"Table 1: cond(H) · tuning {report['tuning']}")
    for column in ("loop", "MPC", "ours", "paper"):
        table.add_column(column, justify="right")
    for sub, kind, e in rows:
        paper = report["paper"][sub][kind]["condition_number"]
        table.add_row(sub.upper(), kind.upper(), f"{e['condition_number']:.4g}", f"{paper:.5g}")
    console.print(table)
    console.print("With Nc = 1 and the paper's TS model the Hessian is (3 x 3) a multiple of the "
                  "identity, so its condition number is 1 whatever the weights: the paper's "
                  "3.46e3 and 51.56 cannot come from its stated settings (the default tuning's "
                  "attitude-loop lag on x and y only makes it slightly anisotropic).")
    poles = Table(title="Figure 10: closed-loop spectral radius rho")
    for column in ("loop", "MPC", "receding horizon", "DLQR eq. 34", "DLQR eq. 29",
                   "beta", "inside beta"):
        poles.add_column(column, justify="right")
    for sub, kind, e in rows:
        if kind == "impc":
            lqr, lqr_tau = (f"{e['dlqr_sigma_spectral_radius']:.4f}",
                            f"{e['dlqr_tau_spectral_radius']:.4f}")
            beta = f"{e['beta']:g}"
            inside = (f"{'yes' if e['receding_inside_beta'] else 'NO'} / "
                      f"{'yes' if e['dlqr_sigma_inside_beta'] else 'NO'}")
        else:
            lqr, lqr_tau, beta, inside = f"{e['dlqr_spectral_radius']:.4f}", "-", "-", "-"
        poles.add_row(sub.upper(), kind.upper(), f"{e['spectral_radius']:.4f}", lqr, lqr_tau,
                      beta, inside)
    console.print(poles)
    console.print(f"TS prediction model: {report.get('ts_model', 'eq. 6')}")
    console.print("DLQR eq. 34: Theorem 1's gain (tau and beta); eq. 29: tau alone (RMPC: the "
                  "plain DLQR).  inside beta: receding horizon / eq. 34.")


def cmd_tuning_map(args: argparse.Namespace) -> int:
    """``sil tuning-map``: the grid flown, printed (and drawn with ``--plot``)."""
    from sil.experiment.scenario_files import load_case
    from sil.study.tuning_map import EVEN_FRACTION, lower_error, plot_map, tuning_map

    with working("sil tuning-map", f"flying {2 * len(args.weights) * len(args.horizons)} "
                                   f"cells of case {args.case}"):
        cells = tuning_map(args.case, input_weights=args.weights, horizons=args.horizons,
                           duration_s=args.duration,
                           constraint_horizon=args.constraint_horizon,
                           inner_loop=args.inner_loop == "lag",
                           speed_margin_m_s=args.speed_margin)
    bound = load_case(args.case).limits.velocity_max_m_s
    if args.plot is not None:
        try:
            plot_map(cells, args.plot, f"case {args.case}: the default tuning but R_bar_T and "
                                       "Np_T (1 UAV)", bound)
        except OSError as exc:
            raise UsageError(f"cannot write {args.plot}: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps(cells))
    else:
        table = Table(title=f"case {args.case}: RMS tracking m / peak |v| m/s "
                            f"(! above {bound:g}) / softened ticks")
        table.add_column("R_bar_T", justify="right")
        table.add_column("Np_T", justify="right")
        for kind in ("impc", "rmpc"):
            table.add_column(kind.upper(), justify="right")
        table.add_column("RMPC/IMPC", justify="right")
        for weight in args.weights:
            for horizon in args.horizons:
                found = {c["kind"]: c for c in cells
                         if c["input_weight"] == weight and c["horizon"] == horizon}

                def cell(c: dict[str, Any]) -> str:
                    return (f"{c['rms_m']:.3f} / {c['peak_speed_m_s']:.2f}"
                            + (" !" if c["peak_speed_m_s"] > bound else "")
                            + f" / {c['softened_ticks']}"
                            + ("" if c["completed"] else " stopped"))
                ratio, winner = lower_error(found["impc"], found["rmpc"])
                table.add_row(f"{weight:g}", str(horizon), cell(found["impc"]),
                              cell(found["rmpc"]), f"{ratio:.2f} {winner}")
        console = Console()
        console.print(table)
        console.print(f"RMPC/IMPC: the ratio of their RMS tracking errors and the smaller one "
                      f"(even: within {EVEN_FRACTION:.0%}; a flight that stopped loses)")
    if args.plot is not None:
        print(f"sil tuning-map: wrote {args.plot}", file=sys.stderr)
    return 0
