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
