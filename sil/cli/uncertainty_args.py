"""The uncertainty options of ``sil run``, ``sil world`` and ``sil study robustness``.

Each option replaces keys of the scenario's ``[uncertainty]`` table
(:mod:`sil.experiment.uncertainty.spec`; the keys it does not name stay as the scenario has
them)::

    --seed N                       seed
    --mismatch A | KEY=A,...       [uncertainty.mismatch]: A sets every width (mass,
                                   arm_length, inertia, rotor_inertia)
    --wind KEY=V,...               [uncertainty.wind]: mean_m_s=E:N:U, w20_m_s=W,
                                   intensity_m_s=SU:SV:SW, altitude_m=H, drag_area_m2=CDA
    --noise KEY=V,...              [uncertainty.noise]: position_std_m=S, velocity_std_m_s=S,
                                   angle_std_rad=S, rate_std_rad_s=S, and each *_bias=X:Y:Z
    --link-delay TICKS             [uncertainty.link] delay_ticks
    --link-loss P                  [uncertainty.link] loss_probability

A vector is written with ``:`` between its three numbers.  The keys and ranges are checked with
the scenario: a refusal names the key (``uncertainty.wind.w20_m_s: must be >= 0.0 ...``).
"""

from __future__ import annotations

import argparse
from typing import Any

from sil.experiment.uncertainty.options import parse_table
from sil.experiment.uncertainty.seeds import MAX_SEED

__all__ = ["add_uncertainty_arguments", "uncertainty_mapping"]

_MISMATCH_KEYS = ("mass", "arm_length", "inertia", "rotor_inertia")


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def _table(shorthand_keys: tuple[str, ...] = ()) -> Any:
    """``argparse`` type of :func:`~sil.experiment.uncertainty.options.parse_table`."""

    def parse(text: str) -> dict[str, Any]:
        try:
            return parse_table(text, shorthand_keys)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be >= 0 and <= {MAX_SEED}, got {value}")
    return value


def _delay(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer number of ticks: {text!r}") from None


def _probability(text: str) -> float:
    return _number(text)


def add_uncertainty_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--seed``, ``--mismatch``, ``--wind``, ``--noise``, ``--link-delay`` and
    ``--link-loss`` to ``parser``."""
    group = parser.add_argument_group(
        "uncertainty", "each replaces keys of the scenario's [uncertainty] table "
        "(docs/robustness.md; default: the scenario's, none for the packaged cases)")
    group.add_argument("--seed", type=_seed, default=None, metavar="N",
                       help="the seed every draw comes from, 0..2**63-1 (default: the "
                            "scenario's, 0)")
    group.add_argument("--mismatch", type=_table(_MISMATCH_KEYS), default=None,
                       metavar="A|KEY=A,...",
                       help="the true plant drawn per UAV, uniform within +-A of the "
                            "nominal: A for every parameter, or mass=, arm_length=, inertia=, "
                            "rotor_inertia= (0 <= A < 1; default: the scenario's, none)")
    group.add_argument("--wind", type=_table(), default=None, metavar="KEY=V,...",
                       help="mean wind and Dryden turbulence: mean_m_s=E:N:U, w20_m_s=W "
                            "or intensity_m_s=SU:SV:SW, altitude_m=H (needed with a "
                            "turbulence), drag_area_m2=CDA (default: the scenario's, calm air)")
    group.add_argument("--noise", type=_table(), default=None, metavar="KEY=V,...",
                       help="Gaussian noise on the state each controller sees: "
                            "position_std_m=, velocity_std_m_s=, angle_std_rad=, "
                            "rate_std_rad_s=, and biases such as position_bias_m=X:Y:Z "
                            "(default: the scenario's, none)")
    group.add_argument("--link-delay", type=_delay, default=None, metavar="TICKS",
                       help="delay of every neighbour state, in TS ticks (default: the "
                            "scenario's, 0)")
    group.add_argument("--link-loss", type=_probability, default=None, metavar="P",
                       help="probability that a neighbour state is lost, 0 <= P < 1 (default: the "
                            "scenario's, 0)")


def uncertainty_mapping(args: argparse.Namespace) -> dict[str, Any] | None:
    """The ``[uncertainty]`` keys the options give (``None``: no option given)."""
    mapping: dict[str, Any] = {}
    if args.seed is not None:
        mapping["seed"] = args.seed
    for name in ("mismatch", "wind", "noise"):
        if getattr(args, name) is not None:
            mapping[name] = getattr(args, name)
    link: dict[str, Any] = {}
    if args.link_delay is not None:
        link["delay_ticks"] = args.link_delay
    if args.link_loss is not None:
        link["loss_probability"] = args.link_loss
    if link:
        mapping["link"] = link
    return mapping or None
