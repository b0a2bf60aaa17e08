"""The simulator, flight software, planner and analyses: pure compiled cores (numba) on flat arrays.

Importing the package makes numba's reference counts plain increments instead
of atomic ones (`plain_refcounts`), before numba builds its runtime.
"""


def _counting_inc_dec(module, op, ordering):
    """numba's `nrt_atomic_add/sub` without the lock, returning the NEW count as the atomic one does.

    numba's own non-atomic variant (`_disable_atomicity`, numba 0.68.1 and earlier) returns the old
    count: `NRT_decref` then never sees zero, so no meminfo is ever freed and every array a compiled
    call receives or allocates stays alive (19 meminfos, ~2 kB, per `Flight.tick`: 1.5 GB an hour in
    the server).  bench/numba_nonatomic_leak.py reproduces it for an upstream report.
    """
    from llvmlite import ir
    from numba.core.runtime.nrtdynmod import _word_type
    fn = ir.Function(module, ir.FunctionType(_word_type, [_word_type.as_pointer()]), name=f"nrt_atomic_{op}")
    [ptr] = fn.args
    builder = ir.IRBuilder(fn.append_basic_block())
    new = getattr(builder, op)(builder.load(ptr), ir.Constant(_word_type, 1))
    builder.store(new, ptr)
    builder.ret(new)
    return fn


def plain_refcounts() -> bool:
    """Non-atomic NRT reference counts for this process; True if they are (numba's runtime not built yet).

    Every array a compiled function binds, slices or passes on is reference-counted, and numba counts
    atomically (a locked instruction, ~20 cycles) in case two threads share an array: that was 43 % of
    a closed-loop tick (0.97 -> 0.55 us; bench/bench_fleet.py, EXPERIMENTS.md; measured while the plain
    counts leaked, see `_counting_inc_dec`: to be measured again on a quiet machine).  No compiled function here releases the
    GIL (no `nogil`, no `parallel`: tests/test_dynamics.py checks), so no two threads ever count
    at once and the atomicity buys nothing.  `_disable_atomicity` is numba's own switch for measuring
    exactly this, and its counting functions are replaced by `_counting_inc_dec` (numba's leak every
    meminfo); on a numba without them, or once its runtime is built, nothing changes.
    QBALL_NUMBA_ATOMIC_REFCOUNTS=1 in the environment keeps numba's atomic counts (the benchmark's baseline).
    """
    import os
    if os.environ.get("QBALL_NUMBA_ATOMIC_REFCOUNTS") == "1":
        return False
    try:
        from numba.core.runtime import nrt, nrtdynmod
    except ImportError:
        return False
    if not hasattr(nrtdynmod, "_disable_atomicity") or not hasattr(nrtdynmod, "_define_atomic_inc_dec") \
            or not hasattr(nrtdynmod, "_word_type"):
        return False
    if not getattr(nrt.rtsys, "_init", True):
        nrtdynmod._define_atomic_inc_dec = _counting_inc_dec
        nrtdynmod._disable_atomicity = 1
    return bool(nrtdynmod._disable_atomicity) and nrtdynmod._define_atomic_inc_dec is _counting_inc_dec

plain_refcounts()
