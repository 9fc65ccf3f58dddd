"""``python -m onboard`` is the ``onboard`` command."""

from __future__ import annotations

import sys

from onboard.cli import main

if __name__ == "__main__":
    sys.exit(main())
