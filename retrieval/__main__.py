"""Entry point of ``python -m retrieval`` (see :mod:`retrieval.cli`)."""

from __future__ import annotations

import sys

try:
    from retrieval.cli import main

    sys.exit(main())
except KeyboardInterrupt:  # Ctrl-C during start-up (sentence-transformers import), before serve's handlers
    sys.exit(0)
