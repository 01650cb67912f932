"""The ``sil`` command line.

:mod:`sil.cli.entry` is the program's entry point (it owns the stop signals before anything
heavy loads), :mod:`sil.cli.parser` the sub-commands and their options,
:mod:`sil.cli.commands` which function runs each; the commands themselves are in
:mod:`sil.cli.run`, :mod:`sil.cli.fly`, :mod:`sil.cli.logs` and :mod:`sil.cli.tools`.
"""

from sil.cli.entry import main

__all__ = ["main"]
