import pytest

from elmp.data.generate import GenerateConfig, SampleSpec, generate

SPEC = SampleSpec("mixed", 8, seed=7)


@pytest.fixture(scope="session")
def generated(tmp_path_factory):
    """A small real expert file (8 mixed problems, 2 workers, shards of 3), with its summary."""
    out = tmp_path_factory.mktemp("gen") / "d.h5"
    summary = generate(SPEC, str(out), GenerateConfig(workers=2, shard_size=3), progress=False)
    return out, summary
