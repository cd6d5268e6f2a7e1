"""``python -m gkpca``: the gkpca command line."""

import sys

from .cli import main

sys.exit(main())
