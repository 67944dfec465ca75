"""``python -m lonplan``."""

import sys

from lonplan.cli import main

sys.exit(main())
