"""``python -m sil.cli``: the ``sil`` command."""

import sys

from sil.cli import main

sys.exit(main())
