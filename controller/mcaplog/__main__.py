"""``python -m controller.mcaplog info|recover ...``: the ``strata log`` tools alone."""

import sys

from controller.mcaplog.cli import main

sys.exit(main())
