"""The simulator, flight software, planner and analyses: pure compiled cores (numba) on flat arrays.

Importing the package makes numba's reference counts plain increments instead
of atomic ones (`plain_refcounts`), before numba builds its runtime.
"""


def plain_refcounts() -> bool:
    """Non-atomic NRT reference counts for this process; True if they are (numba's runtime not built yet).

    Every array a compiled function binds, slices or passes on is reference-counted, and numba counts
    atomically (a locked instruction, ~20 cycles) in case two threads share an array: that was 43 % of
    a closed-loop tick (0.97 -> 0.55 us; bench/bench_fleet.py, EXPERIMENTS.md).  No compiled function here releases the
    GIL (no `nogil`, no `parallel`: tests/test_dynamics.py checks), so no two threads ever count
    at once and the atomicity buys nothing.  `_disable_atomicity` is numba's own switch for measuring
    exactly this; on a numba without it, or once its runtime is built, nothing changes.
    QBALL_NUMBA_ATOMIC_REFCOUNTS=1 in the environment keeps numba's atomic counts (the benchmark's baseline).
    """
    import os
    if os.environ.get("QBALL_NUMBA_ATOMIC_REFCOUNTS") == "1":
        return False
    try:
        from numba.core.runtime import nrt, nrtdynmod
    except ImportError:
        return False
    if not hasattr(nrtdynmod, "_disable_atomicity"):
        return False
    if not getattr(nrt.rtsys, "_init", True):
        nrtdynmod._disable_atomicity = 1
    return bool(nrtdynmod._disable_atomicity)

plain_refcounts()
