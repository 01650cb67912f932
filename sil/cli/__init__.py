"""The ``sil`` command line.

:mod:`sil.cli.entry` is the program's entry point (it owns the stop signals before anything
heavy loads), :mod:`sil.cli.parser` the sub-commands and their options,
:mod:`sil.cli.commands` which function runs each; the commands themselves are in
:mod:`sil.cli.run` (with :mod:`sil.cli.physics`), :mod:`sil.cli.fly`, :mod:`sil.cli.logs` and
:mod:`sil.cli.tools`.  A command checks its input, then calls one function of a room below
(:mod:`sil.processes.runs` ...), whose :class:`~sil.processes.run_input.RunInputError` it says in
the same one line as its own.
"""

from sil.cli.entry import main

__all__ = ["main"]
