"""``python -m elmp.checkpoints [CKPT]``: describe the shipped model (or CKPT)."""

import sys

from elmp.checkpoints import describe

print(describe(sys.argv[1] if len(sys.argv) > 1 else None))
