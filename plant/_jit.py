"""One place that decides how the plant's numeric kernels are compiled.

The kernels are plain Python functions compiled by numba (no fastmath: IEEE results, so a run is
bit-for-bit repeatable). ``NUMBA_DISABLE_JIT=1`` runs the very same code as Python, for debugging.
"""

import numba

jit = numba.njit(cache=True, fastmath=False, error_model="numpy")


def direct(dispatcher, *example_args):
    """The compiled function of ``dispatcher`` for the types of ``example_args``, called without numba's
    per-call type dispatch (≈ 5 µs for the plant step's 12 arguments, 68 of them in the parameter tuple;
    the direct entry point costs < 1 µs). The caller must keep passing exactly those types. With
    ``NUMBA_DISABLE_JIT=1`` it is the plain Python function."""
    if not hasattr(dispatcher, "overloads"):
        return dispatcher
    signature = tuple(numba.typeof(a) for a in example_args)
    if signature not in dispatcher.overloads:
        dispatcher.compile(signature)
    return dispatcher.overloads[signature].entry_point
