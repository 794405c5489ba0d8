"""CasADi's OpenBLAS on one thread while IPOPT runs, and as it was afterwards."""

import casadi as ca
import pytest

from visctrl.backends.blas import _casadi_openblas, one_blas_thread


@pytest.fixture
def openblas():
    """The bundled OpenBLAS, loaded by IPOPT's plugin, at two threads (restored after)."""
    x = ca.MX.sym("x")
    ca.nlpsol("s", "ipopt", {"x": x, "f": x**2}, {"ipopt.print_level": 0, "print_time": False})
    lib = _casadi_openblas()
    if lib is None:
        pytest.skip("this CasADi links IPOPT to no bundled OpenBLAS")
    before = lib.openblas_get_num_threads()
    lib.openblas_set_num_threads(2)
    yield lib
    lib.openblas_set_num_threads(before)


def test_one_thread_inside_and_the_count_restored_after(openblas):
    with one_blas_thread():
        assert openblas.openblas_get_num_threads() == 1
    assert openblas.openblas_get_num_threads() == 2


def test_the_count_is_restored_when_the_block_raises(openblas):
    with pytest.raises(KeyboardInterrupt), one_blas_thread():
        raise KeyboardInterrupt
    assert openblas.openblas_get_num_threads() == 2
