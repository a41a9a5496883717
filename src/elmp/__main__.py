"""``python -m elmp`` is the ``elmp`` command."""

import sys

from elmp.cli import main

sys.exit(main())
