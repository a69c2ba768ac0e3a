"""``python -m satqnet_core.cli ...``: the ``satqnet`` command without its console script."""

import sys

from . import main

sys.exit(main())
