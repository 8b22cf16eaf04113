"""``python -m rwhe_graph.app.cli``."""

import sys

from . import main

sys.exit(main())
