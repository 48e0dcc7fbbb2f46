"""``python -m core`` — the same as the ``orient`` command."""

import sys

from .cli import main

sys.exit(main())
