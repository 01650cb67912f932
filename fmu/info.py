"""Tabular description of the FMU's variables (used by ``sil fmu info``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import fmpy

__all__ = ["describe_fmu"]


def describe_fmu(path: Path | str) -> list[dict[str, Any]]:
    """List the model variables of an FMU.

    Parameters
    ----------
    path
        Path of the ``.fmu`` file (or of an extracted FMU directory).

    Returns
    -------
    list of dict
        One row per variable, in modelDescription order, with the keys ``name``,
        ``value_reference``, ``causality``, ``variability``, ``unit``, ``start`` (float or
        None) and ``description``.
    """
    md = fmpy.read_model_description(str(path), validate=False)
    rows: list[dict[str, Any]] = []
    for v in md.modelVariables:
        unit = v.unit
        if unit is None and v.declaredType is not None:
            unit = v.declaredType.unit
        start: Any = v.start
        if start is not None and v.type in ("Real", "Float64", "Float32"):
            start = float(start)
        rows.append(
            {
                "name": v.name,
                "value_reference": v.valueReference,
                "causality": v.causality,
                "variability": v.variability,
                "unit": unit,
                "start": start,
                "description": v.description,
            }
        )
    return rows
