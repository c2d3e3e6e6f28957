"""``python -m hyswarm`` is the ``hyswarm`` command."""

import sys

from .cli import main

sys.exit(main())
