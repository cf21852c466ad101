"""One place that decides how the plant's numeric kernels are compiled.

The kernels are plain Python functions compiled by numba (no fastmath: IEEE results, so a run is
bit-for-bit repeatable). ``NUMBA_DISABLE_JIT=1`` runs the very same code as Python, for debugging.
"""

import hashlib
from pathlib import Path

import numba

from dctsim.ground.files import write_atomic


def drop_stale_cache(here: Path = Path(__file__).parent) -> None:
    """Delete the package's numba cache when any plant source changed since it was written.

    numba checks a cached kernel against its own file's time stamp only, and not even reliably: a kernel
    that inlines another module's function (the plant step calls the hydraulics, the chamfers …) was seen
    to keep the old code after that module changed. One hash over every plant source decides instead.
    Best effort: a read-only install simply keeps whatever cache it has."""
    sources = sorted(p for p in here.rglob("*.py") if "__pycache__" not in p.parts)
    digest = hashlib.sha256(
        b"".join(str(p.relative_to(here)).encode() + p.read_bytes() for p in sources)
    ).hexdigest()
    cache = here / "__pycache__"
    stamp = cache / "numba-sources.sha256"
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for folder in [cache, *here.rglob("__pycache__")]:  # every subfolder's kernels too
            for path in list(folder.glob("*.nbi")) + list(folder.glob("*.nbc")):
                path.unlink(missing_ok=True)
        write_atomic(stamp, digest)
    except OSError:
        pass


drop_stale_cache()
jit = numba.njit(cache=True, fastmath=False, error_model="numpy")
#: the blocks of the plant step: inlined into the step at numba's level, so that splitting the step into named
#: functions costs nothing (called, each would copy the 70-field parameter tuple). A block takes scalars, not
#: the state arrays: every array passed into an inlined call is reference-counted, ≈ 18 ns a call
block = numba.njit(cache=True, fastmath=False, error_model="numpy", inline="always")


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
