"""``python3 -m optik``: the ``optik`` command (see :mod:`optik.cli`)."""

from __future__ import annotations

import sys

from .cli import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
