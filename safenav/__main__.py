"""``python -m safenav``: the ``safenav`` command."""

import sys

from safenav.cli import main

sys.exit(main())
