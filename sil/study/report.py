"""The report of a robustness study (``sil study report DIR``): what the table of flights shows.

Per controller: its samples, its success rate with a Wilson 95 % interval, the rate of samples
that violated each constraint (with its interval), and the RMS tracking and formation errors
(median, p95, max).  Then the paired differences of the *subject* (IMPC when the study flew it,
else the first controller listed) minus each other controller, of both RMS errors: the
Hodges-Lehmann difference with its 95 % interval and the two-sided Wilcoxon signed-rank p
(:mod:`sil.study.statistics`), and a verdict that names a better controller only when the
test rejects at :data:`ALPHA` *and* the interval excludes zero.  Last, the :data:`WORST_COUNT`
worst flights of any controller: most vehicles crashed first, then stopped early, then the
largest RMS tracking error (a flight without one ranks above every one with), each with the
command that re-flies it with a full log.

A flight that raised instead of flying (stop reason ``error: ...``, :data:`FLIGHT_ERROR_PREFIX`)
has no figures: it counts as a failure and is left out of the violation rates.  A figure that is
NaN is left out of its summary and its pairs, and counted.  In the JSON, NaN and infinity are
``null``.
"""

from __future__ import annotations

import json
import math
import shlex
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from sil.study.robustness_spec import StudyError, load_study
from sil.study.statistics import paired_difference, summarize, wilson_interval

__all__ = [
    "ALPHA",
    "COLUMNS",
    "ERROR_FIGURES",
    "FLIGHT_ERROR_PREFIX",
    "VIOLATIONS",
    "WORST_COUNT",
    "StudyReportError",
    "errors_after_s",
    "format_report",
    "main_report",
    "refly_command",
    "study_report",
    "success_criterion",
]

#: The level of every test (each comparison on its own, not adjusted for their number).
ALPHA = 0.05
#: The report's text is at most this wide.
COLUMNS = 80
#: How many worst flights the report lists.
WORST_COUNT = 5
#: The figures summarised and compared: (column, what it is, the better one "... than" the other).
ERROR_FIGURES = (
    ("rms_tracking_m", "RMS tracking error", "tracks better than"),
    ("rms_formation_m", "RMS formation error", "holds the formation better than"),
)
#: Each constraint violation: (its name, the column, the column's value that is a violation).
VIOLATIONS = (
    ("speed above bound", "speed_time_above_s", lambda v: v > 0.0),
    ("rate above bound", "rate_time_above_s", lambda v: v > 0.0),
    ("softened ticks", "softened_ticks", lambda v: v > 0),
    ("QP failures", "qp_failures", lambda v: v > 0),
    ("crashed", "crashed", lambda v: v > 0),
    ("stopped early", "completed", lambda v: not v),
)
#: The stop reason of a flight that raised instead of flying (:func:`sil.study.sample_flight.
#: error_row`): no figures; it counts as a failure, not in the violation rates.
FLIGHT_ERROR_PREFIX = "error:"
_SUBJECT = "impc"
_LABEL_WIDTH = 19
_CELL_WIDTH = 20


class StudyReportError(StudyError):
    """A study directory that cannot be reported on: one line (a ``ValueError``, as every
    :class:`~sil.study.robustness_spec.StudyError`)."""


# --- the figures -------------------------------------------------------------------------------

def _controllers(rows: Sequence[Mapping[str, Any]], config: Mapping[str, Any]) -> list[str]:
    """The study's controllers in its order, then any other one the rows hold."""
    listed = [str(c) for c in config.get("controllers") or ()]
    return list(dict.fromkeys([*listed, *(str(r["controller"]) for r in rows)]))


def _present(value: Any) -> bool:
    """Whether a cell holds a figure (not ``None``, not a NaN or infinite float)."""
    return value is not None and not (isinstance(value, float) and not math.isfinite(value))


def _figure(value: Any) -> float:
    """A cell as a float, NaN when it holds no figure."""
    return float(value) if _present(value) else math.nan


def _rate(flags: Iterable[bool]) -> dict[str, Any]:
    """``k`` of ``n`` with its rate and Wilson 95 % interval (``None`` figures when n = 0)."""
    values = list(flags)
    k, n = sum(values), len(values)
    if n == 0:
        return {"k": 0, "n": 0, "rate": None, "ci": [None, None]}
    return {"k": k, "n": n, "rate": k / n, "ci": list(wilson_interval(k, n))}


def _violations(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The rate of each :data:`VIOLATIONS` over the rows whose column has a figure."""
    out = {}
    for name, column, violated in VIOLATIONS:
        values = [r[column] for r in rows if _present(r[column])]
        out[name] = _rate(violated(v) for v in values)
    return out


def _controller_figures(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    errors = {column: asdict(summarize([_figure(r[column]) for r in rows]))
              for column, _, _ in ERROR_FIGURES}
    separations = [float(r["min_separation_m"]) for r in rows if _present(r["min_separation_m"])]
    flown = [r for r in rows if not str(r["stop_reason"]).startswith(FLIGHT_ERROR_PREFIX)]
    return {"samples": len(rows), "flight_errors": len(rows) - len(flown),
            "success": _rate(bool(r["success"]) for r in rows),
            "violations": _violations(flown), "errors": errors,
            "closest_approach_m": min(separations) if separations else None}


def _p_text(p: float) -> str:
    return "p < 1e-16" if p < 1e-16 else f"p = {p:.2g}"


def _metres(value: float) -> str:
    return f"{value:.3g}"


def _interval(low: float | None, high: float | None) -> str:
    if low is None or high is None:
        return "[unbounded: too few pairs]"
    return f"[{_metres(low)}, {_metres(high)}]"


def _verdict(figure: tuple[str, str, str], subject: str, other: str,
             diff: dict[str, Any]) -> tuple[bool, str, str]:
    """Whether ``subject - other`` differs at :data:`ALPHA`, the conclusion in plain words and
    the figures it rests on."""
    _, _, better = figure
    if diff["pairs"] == 0:
        return False, "no pairs to compare", ""
    low, high = diff["low"], diff["high"]
    figures = (f"median difference (HL) {_metres(diff['estimate'])} m "
               f"{_interval(low, high)}, "
               f"{_p_text(diff['p_value'])}, {diff['pairs']} pairs")
    significant = (diff["p_value"] < ALPHA and low is not None and high is not None
                   and (high < 0.0 or low > 0.0))
    if not significant:
        return False, f"no significant difference at {_percent(ALPHA)}", figures
    first, second = (subject, other) if diff["estimate"] < 0.0 else (other, subject)
    return True, f"{first.upper()} {better} {second.upper()}", figures


def _percent(fraction: float) -> str:
    return f"{100 * fraction:g} %"


def _comparisons(rows: Sequence[Mapping[str, Any]], controllers: list[str]) -> list[dict]:
    """The paired differences of the subject minus each other controller, per error figure."""
    if len(controllers) < 2:
        return []
    subject = _SUBJECT if _SUBJECT in controllers else controllers[0]
    by_controller = {c: [r for r in rows if r["controller"] == c] for c in controllers}
    out = []
    for other in (c for c in controllers if c != subject):
        for figure in ERROR_FIGURES:
            column = figure[0]
            first = {int(r["sample"]): _figure(r[column]) for r in by_controller[subject]}
            second = {int(r["sample"]): _figure(r[column]) for r in by_controller[other]}
            diff = _json_safe(asdict(paired_difference(first, second)))
            significant, conclusion, figures = _verdict(figure, subject, other, diff)
            out.append({"figure": column, "subject": subject, "other": other, **diff,
                        "significant": significant, "conclusion": conclusion,
                        "verdict": f"{conclusion}: {figures}" if figures else conclusion})
    return out


def _badness(row: Mapping[str, Any], order: list[str]) -> tuple:
    rms = row["rms_tracking_m"]
    return (-int(row["crashed"]), bool(row["completed"]),
            -(float(rms) if _present(rms) else math.inf),
            int(row["sample"]), order.index(str(row["controller"])))


def refly_command(directory: str, sample: int, controller: str) -> str:
    """The command that re-flies one sample of one controller with a full log."""
    return f"sil study refly {shlex.quote(directory)} {sample} {controller}"


def _worst(rows: Sequence[Mapping[str, Any]], controllers: list[str],
           directory: str) -> list[dict]:
    ranked = sorted(rows, key=lambda r: _badness(r, controllers))[:WORST_COUNT]
    return [{"sample": int(r["sample"]), "controller": str(r["controller"]),
             "rms_tracking_m": r["rms_tracking_m"], "rms_formation_m": r["rms_formation_m"],
             "crashed": int(r["crashed"]), "completed": bool(r["completed"]),
             "stop_reason": str(r["stop_reason"]),
             "command": refly_command(directory, int(r["sample"]), str(r["controller"]))}
            for r in ranked]


def _json_safe(value: Any) -> Any:
    """``value`` with every NaN or infinite float as ``None`` (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


_STUDY_KEYS = ("case", "n_uavs", "controllers", "samples", "seed", "duration_s", "tuning",
               "uncertainty", "vary")


def success_criterion() -> str:
    """The study's success criterion in words (:mod:`sil.study.sample_flight` judges it)."""
    from sil.study.sample_flight import FORMATION_BOUND_M, TRANSIENT_S

    return (f"completed, no vehicle crashed, no two closer than the collision distance, and "
            f"the formation error within {FORMATION_BOUND_M:g} m after the first "
            f"{TRANSIENT_S:g} s")


def errors_after_s() -> float:
    """The errors of the table are taken after this transient [s]."""
    from sil.study.sample_flight import TRANSIENT_S

    return TRANSIENT_S


def study_report(rows: Sequence[Mapping[str, Any]], config: Mapping[str, Any],
                 directory: str = "DIR") -> dict[str, Any]:
    """The figures of a study (module docstring), JSON-able (NaN and infinity as ``None``).

    Parameters
    ----------
    rows : sequence of mapping
        One per (sample, controller), the columns of the study's table.
    config : mapping
        The study's configuration (its ``study.json``).
    directory : str
        The study directory as the user names it, for the re-fly commands.

    Raises
    ------
    StudyReportError
        No rows.
    """
    if not rows:
        raise StudyReportError(f"{directory}: the study has no results yet")
    controllers = _controllers(rows, config)
    per_controller = {c: _controller_figures([r for r in rows if r["controller"] == c])
                      for c in controllers}
    return _json_safe({
        "directory": directory,
        "study": {**{key: config.get(key) for key in _STUDY_KEYS},
                  "success_criterion": success_criterion(), "errors_after_s": errors_after_s()},
        "alpha": ALPHA,
        "controllers": per_controller,
        "comparisons": _comparisons(rows, controllers),
        "worst": _worst(rows, controllers, directory),
    })


# --- the text ----------------------------------------------------------------------------------

def _shown(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_shown(v) for v in value) + "]"
    return str(value)


def _is_nil(value: Any) -> bool:
    if isinstance(value, list | tuple):
        return all(_is_nil(v) for v in value)
    return value is None or value is False or (isinstance(value, int | float) and value == 0)


def _settings(table: Any, prefix: str = "") -> list[str]:
    """``key value`` of every setting of a nested table that is not nil (0, empty, None)."""
    if not isinstance(table, Mapping):
        return [] if _is_nil(table) else [f"{prefix} {_shown(table)}".strip()]
    out = []
    for key, value in table.items():
        out.extend(_settings(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def _wrapped(text: str, indent: str = "  ") -> list[str]:
    """``text`` in lines of at most :data:`COLUMNS` (a number stays with its unit ``%``)."""
    lines = textwrap.wrap(text.replace(" %", "\u00a0%"), COLUMNS, subsequent_indent=indent,
                          break_on_hyphens=False, break_long_words=False)
    return [line.replace("\u00a0", " ") for line in lines] or [""]


def _varied(vary: Any) -> list[str]:
    """Each ``--vary`` of the study in words."""
    out = []
    for v in vary or ():
        if v.get("integer"):
            out.append(f"{v['key']} integers {int(v['low'])}..{int(v['high'])}")
        else:
            out.append(f"{v['key']} uniform on [{_shown(v['low'])}, {_shown(v['high'])})")
    return out


def _header(report: Mapping[str, Any]) -> list[str]:
    study = report["study"]
    duration = study.get("duration_s")
    flown = f"{_shown(duration)} s" if duration else "the whole case"
    lines = _wrapped(f"Robustness study {report['directory']}: case {study.get('case')}, "
                     f"{study.get('n_uavs')} UAVs, {flown}, tuning {study.get('tuning')}, "
                     f"{study.get('samples')} samples, seed {study.get('seed')}")
    drawn = ", ".join(_settings(study.get("uncertainty") or {})) or "none"
    lines += _wrapped(f"uncertainty (each sample its own seed): {drawn}")
    if study.get("vary"):
        lines += _wrapped("varied per sample: " + ", ".join(_varied(study["vary"])))
    lines += _wrapped(f"success: {study['success_criterion']}")
    lines += _wrapped(f"errors: RMS over the vehicles flying, after the first "
                      f"{_shown(study['errors_after_s'])} s")
    return lines


def _row(label: str, cells: Iterable[str]) -> str:
    return (label.ljust(_LABEL_WIDTH) + "".join(c.rjust(_CELL_WIDTH) for c in cells)).rstrip()


def _rate_cell(rate: Mapping[str, Any]) -> str:
    if rate["n"] == 0:
        return "-"
    low, high = rate["ci"]
    return f"{100 * rate['rate']:.1f} [{100 * low:.1f},{100 * high:.1f}]"


def _number_cell(value: Any) -> str:
    return "-" if value is None else f"{value:.4g}"


def _table(report: Mapping[str, Any]) -> list[str]:
    figures = report["controllers"]
    names = list(figures)
    lines = ["", _row("", names), _row("samples", (str(figures[c]["samples"]) for c in names)),
             *([_row("flight errors", (str(figures[c]["flight_errors"]) for c in names))]
               if any(figures[c]["flight_errors"] for c in names) else []),
             "rates [%] (Wilson 95 %)",
             _row("  success", (_rate_cell(figures[c]["success"]) for c in names))]
    for name, _, _ in VIOLATIONS:
        lines.append(_row(f"  {name}", (_rate_cell(figures[c]["violations"][name])
                                        for c in names)))
    for column, what, _ in ERROR_FIGURES:
        lines.append(f"{what} [m]")
        for stat in ("median", "p95", "max"):
            lines.append(_row(f"  {stat}", (_number_cell(figures[c]["errors"][column][stat])
                                            for c in names)))
        if any(figures[c]["errors"][column]["excluded"] for c in names):
            lines.append(_row("  no figure (NaN)", (str(figures[c]["errors"][column]["excluded"])
                                                    for c in names)))
    lines.append(_row("closest approach [m]", (_number_cell(figures[c]["closest_approach_m"])
                                               for c in names)))
    return lines


def _comparison_lines(report: Mapping[str, Any]) -> list[str]:
    comparisons = report["comparisons"]
    if not comparisons:
        return []
    subject = comparisons[0]["subject"].upper()
    lines = ["", *_wrapped(
        f"Paired differences, {subject} minus each other controller over the samples both "
        f"flew (negative: {subject} lower). HL: the Hodges-Lehmann median difference and its "
        f"95 % interval; p: two-sided Wilcoxon signed-rank test, zeros dropped; each test at "
        f"{_percent(ALPHA)}, not adjusted for the {len(comparisons)} tests.", indent="")]
    for comparison in comparisons:
        what = next(w for c, w, _ in ERROR_FIGURES if c == comparison["figure"])
        counts = [f"{comparison['pairs']} pairs"] + [
            f"{comparison[key]} {label}" for key, label in
            (("excluded", "excluded: no figure"), ("unpaired", "unpaired")) if comparison[key]]
        lines += _wrapped(f"{what}, {subject} - {comparison['other'].upper()}, "
                          f"{', '.join(counts)}:")
        if comparison["pairs"]:
            interval = _interval(comparison["low"], comparison["high"])
            lines.append(f"  HL {_metres(comparison['estimate'])} m {interval}, "
                         f"{_p_text(comparison['p_value'])} ({comparison['method']})")
        lines.append(f"  -> {comparison['conclusion']}")
    return lines


def _command_lines(command: str) -> list[str]:
    """The command, split with ``\\`` continuations where it is wider than the page."""
    if len(command) + 2 <= COLUMNS:
        return [f"  {command}"]
    words = shlex.split(command)
    head, directory, tail = " ".join(words[:3]), shlex.quote(words[3]), " ".join(words[4:])
    return [f"  {head} \\", f"    {directory} \\", f"    {tail}"]


def _worst_lines(report: Mapping[str, Any]) -> list[str]:
    lines = ["", f"The {len(report['worst'])} worst flights (most crashed, stopped early, "
                 "largest RMS tracking):"]
    for worst in report["worst"]:
        stopped = f"stopped: {_clipped(worst['stop_reason'])}"
        state = (f"{worst['crashed']} crashed" if worst["crashed"] else
                 "completed" if worst["completed"] else stopped)
        lines += _wrapped(f"sample {worst['sample']} {worst['controller']}: RMS tracking "
                          f"{_error_text(worst['rms_tracking_m'])}, formation "
                          f"{_error_text(worst['rms_formation_m'])}, {state}")
        lines += _command_lines(worst["command"])
    return lines


def _clipped(text: str, width: int = 60) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


def _error_text(value: float | None) -> str:
    return "none" if value is None else f"{value:.4g} m"


def format_report(report: Mapping[str, Any]) -> str:
    """The report as text at most :data:`COLUMNS` wide (but for a study directory path too
    long to fit on a line of its own)."""
    lines = (_header(report) + _table(report) + _comparison_lines(report)
             + _worst_lines(report))
    return "\n".join(lines) + "\n"


# --- the command -------------------------------------------------------------------------------

def _read_study(directory: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The rows and the configuration of the study in ``directory``.

    Raises
    ------
    StudyError
        Not a study directory (:func:`~sil.study.robustness_spec.load_study`), or its table
        cannot be read.
    """
    from sil.study.store import read_rows

    if not directory.is_dir():
        raise StudyReportError(f"{directory}: no such study directory")
    study, _ = load_study(directory)
    try:
        rows = read_rows(directory)
    except StudyError:
        raise
    except (OSError, ValueError) as exc:
        raise StudyReportError(f"{directory}: cannot read the study's table ({exc})") from None
    return rows, study.to_mapping()


def main_report(args: Any) -> int:
    """``sil study report DIR [--plot DIR] [--json]``: print the report (text or JSON) and
    write its figures.

    Parameters
    ----------
    args : argparse.Namespace
        ``dir`` (the study), ``plot`` (a directory for the figures, or ``None``), ``json``.

    Raises
    ------
    StudyError
        A missing, foreign or empty study directory (:class:`StudyReportError` or the
        engine's), or figures that cannot be written.
    """
    rows, config = _read_study(Path(args.dir))
    report = study_report(rows, config, directory=str(args.dir))
    if args.plot:
        from sil.study.report_plots import plot_study

        try:
            paths = plot_study(rows, list(report["controllers"]), Path(args.plot),
                               _plot_title(report))
        except OSError as exc:
            raise StudyReportError(f"--plot {args.plot}: {exc.strerror or exc}") from None
        report["plots"] = [str(p) for p in paths]
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(format_report(report), end="")
        for path in report.get("plots", ()):
            print(f"wrote {path}")
    return 0


def _plot_title(report: Mapping[str, Any]) -> str:
    study = report["study"]
    return (f"Case {study.get('case')}, {study.get('n_uavs')} UAVs, "
            f"{study.get('samples')} samples ({report['directory']})")
