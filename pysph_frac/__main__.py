"""``python -m pysph_frac``: the ``pysph-frac`` command line."""

import sys

from .cli import main

sys.exit(main())
