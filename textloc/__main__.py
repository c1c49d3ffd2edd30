"""``python -m textloc`` is the ``textloc`` command."""

import sys

from .cli import main

sys.exit(main())
