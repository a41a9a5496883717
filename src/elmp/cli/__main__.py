"""``python -m elmp.cli`` (torchrun starts the CLI this way)."""

import sys

from elmp.cli import main

sys.exit(main())
