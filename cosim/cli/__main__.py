"""``python -m cosim.cli``: the ``bikefmu`` command."""

import sys

from cosim.cli import main

sys.exit(main())
