"""``python -m omniexp.report``."""

import sys

from omniexp.report.cli import main

sys.exit(main())
