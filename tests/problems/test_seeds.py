"""Reserved seed ranges and family seeds (elmp.problems.seeds)."""

import zlib

import pytest

from elmp.errors import InputError
from elmp.problems.seeds import APG_BASE, HELDOUT, check_training_ids, family_seed, is_heldout, seed_of


def test_family_seed_depends_on_the_name_alone():
    assert family_seed("tabletop", APG_BASE) == APG_BASE + 1000 * (zlib.crc32(b"tabletop") % 1000)
    seeds = {e: family_seed(e, APG_BASE) for e in ("tabletop", "cubby", "dresser", "cabinet", "bin")}
    assert len(set(seeds.values())) == 5  # the shipped families do not share one
    assert all(s >= APG_BASE for s in seeds.values())  # never in the reserved evaluation ranges
    assert family_seed("tabletop", APG_BASE + 1) == seeds["tabletop"] + 1


def test_ids_carry_their_seed_and_the_split_is_enforced():
    assert seed_of("tabletop-9001-000003") == 9001 and is_heldout("tabletop-9001-000003")
    assert seed_of("tabletop-9001-000003~w2") == 9001 and seed_of("external-7") is None
    check_training_ids(["tabletop-7-000001", "cubby-20000-000000"])
    with pytest.raises(InputError, match="reserved"):
        check_training_ids([f"bin-{HELDOUT.start}-000000"])
