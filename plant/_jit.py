"""One place that decides how the plant's numeric kernels are compiled.

The kernels are plain Python functions compiled by numba (no fastmath: IEEE results, so a run is
bit-for-bit repeatable). ``NUMBA_DISABLE_JIT=1`` runs the very same code as Python, for debugging.
"""

import numba

jit = numba.njit(cache=True, fastmath=False, error_model="numpy")
