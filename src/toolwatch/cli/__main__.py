"""``python -m toolwatch.cli``."""

import sys

from toolwatch.cli import main

sys.exit(main())
