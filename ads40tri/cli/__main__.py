"""``python -m ads40tri.cli``."""

import sys

from ads40tri.cli import main

sys.exit(main())
