"""core/jit.index: an array index known >= 0, unsigned when compiled (no wrap-around code)."""


def test_index_is_the_same_number_compiled_and_interpreted():
    """The int itself interpreted, the same value as an unsigned integer compiled."""
    import numpy as np
    from numba import njit

    from passivelink.core.jit import index, register_all

    register_all()  # what every compiling module does first (core/jitcache.configure_cache)

    @njit
    def pick(a, i):
        return a[index(i)], index(i)

    a = np.arange(10.0)
    for i in (0, 3, 9):
        assert index(i) == i
        v, k = pick(a, i)
        assert v == a[i] and int(k) == i
