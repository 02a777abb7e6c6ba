"""``python -m app.cli``: the same as ``mmlab``."""

import sys

from app.cli.entry import main

sys.exit(main())
