"""``python -m snn_cl.cli``: the ``snn-cl`` front door (as when ``snn_cl/cli.py`` was one module)."""

import sys

from snn_cl.cli import main

sys.exit(main())
