"""Reserved problem-seed ranges: what training may sample, and what only evaluation may.

Sampled problem ids are ``{env}-{seed}-{index:06d}`` (``elmp.problems.sampling``), so the seed of
any sampled problem is known from its id (also of a problem derived from it: ``{id}~w{k}``, a state
the policy visited on it) and the split can be enforced wherever problems enter:

- expert data / BC training: seeds below 8000;
- validation during training: 8000–8999;
- held-out benchmark sets (``elmp benchmark-sets``): 9000–9999 — never trained on;
- APG training problems: 20000 and up.

Imported external problems (ids without a seed) are evaluation-only by convention.
"""

from __future__ import annotations

import re
import zlib

from elmp.errors import InputError

VALIDATION = range(8000, 9000)
HELDOUT = range(9000, 10_000)
APG_BASE = 20_000
#: a derived problem keeps its source's id and seed: each ``~w<k>`` is a DAgger state (elmp.training.dagger)
_ID = re.compile(r"^(?P<env>[a-z_]+)-(?P<seed>\d+)-(?P<index>\d+)(?:~w\d+)*$")


def family_seed(env: str, seed: int) -> int:
    """The sampling seed of scene family ``env`` in a run seeded ``seed``: ``seed`` plus a multiple
    of 1000 drawn from the family's name (CRC-32), so that a family's problems depend on its name
    alone — never on which other families exist or on their order."""
    return int(seed) + 1000 * (zlib.crc32(env.encode("utf-8")) % 1000)


def seed_of(problem_id: str) -> int | None:
    """The sampling seed in a sampled problem's id, or None for other ids."""
    m = _ID.match(problem_id)
    return int(m.group("seed")) if m else None


def is_heldout(problem_id: str) -> bool:
    s = seed_of(problem_id)
    return s is not None and s in HELDOUT


def check_training_ids(ids, what: str = "training data") -> None:
    """Refuse training on held-out (benchmark) or validation problems."""
    bad = [i for i in ids if (s := seed_of(i)) is not None and (s in HELDOUT or s in VALIDATION)]
    if bad:
        raise InputError(
            f"{what} holds {len(bad)} problems from reserved evaluation seeds (e.g. {bad[0]!r}; seeds "
            f"{VALIDATION.start}-{HELDOUT.stop - 1} are for validation and held-out benchmarks only)",
            "problems",
        )
