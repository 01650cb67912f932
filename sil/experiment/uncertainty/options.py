"""The command-line form of an ``[uncertainty]`` override: ``KEY=V,KEY=X:Y:Z`` tables and the
flags that carry them, read and written (``sil run`` parses them; a distributed run's world is
started with the flags that give back its override exactly).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["FLAG_TABLES", "MAX_OPTION_CHARS", "format_table", "parse_table", "to_flags"]

#: The flags that each carry a whole table.
FLAG_TABLES = ("mismatch", "wind", "noise")
#: The longest option value read (every key of a table fits in a few hundred characters).
MAX_OPTION_CHARS = 1_000


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"not a number: {text!r}") from None


def parse_table(text: str, shorthand_keys: tuple[str, ...] = ()) -> dict[str, Any]:
    """``KEY=V[,KEY=V...]`` as a table, each ``V`` a number or ``X:Y:Z`` (a list); a lone
    number sets every key of ``shorthand_keys`` (when given).

    Raises
    ------
    ValueError
        One line: too long, not ``KEY=VALUE``, a key twice, not a number.
    """
    if len(text) > MAX_OPTION_CHARS:
        raise ValueError(f"longer than {MAX_OPTION_CHARS} characters")
    if shorthand_keys and "=" not in text:
        return dict.fromkeys(shorthand_keys, _number(text))
    table: dict[str, Any] = {}
    for item in text.split(","):
        key, equals, value = item.partition("=")
        key = key.strip()
        if not equals or not key:
            raise ValueError(f"expected KEY=VALUE[,KEY=VALUE...], got {item!r}")
        if key in table:
            raise ValueError(f"{key} given twice")
        parts = value.split(":")
        table[key] = _number(value) if len(parts) == 1 else [_number(p) for p in parts]
    return table


def format_table(table: Mapping[str, Any]) -> str:
    """The text :func:`parse_table` reads back as ``table`` (numbers in ``repr``: exact)."""
    def shown(value: Any) -> str:
        if isinstance(value, list | tuple):
            return ":".join(repr(float(v)) for v in value)
        return repr(float(value))

    return ",".join(f"{key}={shown(value)}" for key, value in table.items())


def to_flags(override: Mapping[str, Any]) -> list[str]:
    """The flags of ``sil run`` / ``sil world`` that give ``override`` (the keys a run's
    :attr:`~sil.wire.runspec.RunSpec.uncertainty` replaces) exactly."""
    flags: list[str] = []
    if "seed" in override:
        flags += ["--seed", str(int(override["seed"]))]
    for name in FLAG_TABLES:
        if override.get(name):
            flags += [f"--{name}", format_table(override[name])]
    link = override.get("link") or {}
    if "delay_ticks" in link:
        flags += ["--link-delay", str(int(link["delay_ticks"]))]
    if "loss_probability" in link:
        flags += ["--link-loss", repr(float(link["loss_probability"]))]
    return flags
