"""Entry point of ``python -m retrieval`` (see :mod:`retrieval.cli`)."""

from __future__ import annotations

import sys

from retrieval.cli import main

sys.exit(main())
