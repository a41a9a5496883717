import pytest
import torch

from elmp.runtime import torch_threads


def test_torch_threads_sets_and_restores():
    old = torch.get_num_threads()
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == old


def test_torch_threads_restores_after_an_error():
    old = torch.get_num_threads()
    with pytest.raises(KeyError):
        with torch_threads(1):
            raise KeyError("x")
    assert torch.get_num_threads() == old


def test_torch_threads_none_leaves_the_setting():
    old = torch.get_num_threads()
    with torch_threads(None):
        assert torch.get_num_threads() == old


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_torch_threads_refuses_bad_counts(bad):
    with pytest.raises(ValueError, match="thread count"):
        with torch_threads(bad):
            pass


def test_torch_threads_also_sets_and_restores_numbas_workers():
    """The ball query is a numba prange kernel: a one-thread block must keep it to one worker too."""
    import numba

    old = numba.get_num_threads()
    with torch_threads(1):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == old


def test_the_block_limits_numpys_blas_and_restores_it():
    from threadpoolctl import threadpool_info

    from elmp.runtime import torch_threads

    def blas():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas()
    assert before  # numpy's BLAS is found
    with torch_threads(1):
        assert set(blas()) == {1}
    assert blas() == before


def test_the_limit_covers_the_blas_that_numbas_dot_loads_later():
    """numba's compiled ``np.dot`` (the numpy policy step) calls scipy's own OpenBLAS, which a fresh
    process loads only when a kernel first links it: a thread limit set before must cover it too
    (left at the machine's core count it spins beside another job; reports/speed). In a fresh
    process with torch loaded (then OMP_NUM_THREADS, read by OpenBLAS as it loads, is not what
    limits it): set_threads(1), then a compiled dot; every BLAS pool then has one thread, scipy's among them."""
    import json
    import subprocess
    import sys

    code = (
        "import json, numpy as np, torch\n"
        "from elmp.runtime import set_threads\n"
        "set_threads(1)\n"
        "from elmp.policy.fast import _mlp, pack_mlps\n"
        "packed = pack_mlps([torch.nn.Sequential(torch.nn.Linear(3, 2))])\n"
        "_mlp(np.ones((5, 3), np.float32), 0, 1, *packed[1:])\n"
        "from threadpoolctl import threadpool_info\n"
        "print(json.dumps([[i['filepath'], i['num_threads']] for i in threadpool_info() if i['user_api'] == 'blas']))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    pools = json.loads(out.stdout.strip().splitlines()[-1])
    assert any("scipy_openblas-" in path or "scipy/" in path for path, _ in pools), pools  # (numba's BLAS is found)
    assert {n for _, n in pools} == {1}, pools
