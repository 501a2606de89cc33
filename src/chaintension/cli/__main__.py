"""``python -m chaintension.cli``."""

import sys

from . import main

sys.exit(main())
