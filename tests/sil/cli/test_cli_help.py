"""Every option of every ``sil`` command says what it takes: its values, its default."""

from __future__ import annotations

import argparse

import pytest

from sil.cli.parser import build_parser


def _commands(parser: argparse.ArgumentParser, prefix: str = "sil"):
    yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, f"{prefix} {name}")


COMMANDS = dict(_commands(build_parser()))


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_option_documents_its_values_and_default(name: str) -> None:
    parser = COMMANDS[name]
    text = parser.format_help()
    problems = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        flag = action.option_strings[-1] if action.option_strings else action.dest
        if not action.help:
            problems.append(f"{flag}: no help")
            continue
        if action.choices is not None:
            missing = [str(c) for c in action.choices if str(c) not in text]
            if missing:
                problems.append(f"{flag}: values {missing} not shown")
        optional = bool(action.option_strings) and not action.required
        has_default = action.default not in (None, False, [], argparse.SUPPRESS)
        if optional and not isinstance(action, argparse._StoreTrueAction) \
                and "default" not in action.help:
            problems.append(f"{flag}: default not stated")
        if optional and has_default and isinstance(action.default, (int, float, str)) \
                and "%(default)" not in action.help and str(action.default) not in action.help:
            problems.append(f"{flag}: default {action.default!r} not shown")
        if action.required and action.option_strings and "required" not in action.help:
            problems.append(f"{flag}: required but its help does not say so")
    assert problems == [], f"{name}: " + "; ".join(problems)


def test_case_lists_the_packaged_cases() -> None:
    text = COMMANDS["sil run"].format_help()
    assert "--case {1,2,2-one-uav}" in text
