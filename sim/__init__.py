"""The simulator, flight software, planner and analyses: pure compiled cores (numba) on flat arrays.

Importing the package makes numba's reference counts plain increments instead
of atomic ones (`plain_refcounts`), before numba builds its runtime.
"""


import hashlib
import os
import shutil
import tempfile
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def source_digest(root: Path = PACKAGE) -> str:
    """A digest of every Python source of the package (paths and contents), 16 hex digits.

    numba invalidates a cached function only when its own file changes, never when a global it
    compiled in from another module does: a cached `sim/control/mixer.py` kept the old `sim/layout.py`
    indices after a parameter slot was added there, read past the parameter vector and corrupted the
    heap.  The compiled code is therefore cached per digest of the whole package (`numba_cache_dir`).
    """
    h = hashlib.blake2b(digest_size=8)
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=d):
            return True
    except OSError:
        return False


def numba_cache_dir() -> Path | None:
    """The folder numba caches this package's compiled code in: `sim/__pycache__/numba/<digest>`
    (under `$QBALL_NUMBA_CACHE` if set, else `~/.cache/qball/numba` when the package folder is read-only);
    the folders of other digests beside it are removed.  None: no writable folder (numba then compiles
    every run)."""
    digest = source_digest()
    bases = [Path(os.environ["QBALL_NUMBA_CACHE"])] if os.environ.get("QBALL_NUMBA_CACHE") else []
    bases += [PACKAGE / "__pycache__" / "numba", Path.home() / ".cache" / "qball" / "numba"]
    for base in bases:
        if _writable(base / digest):
            for old in base.iterdir():
                if old.is_dir() and old.name != digest and len(old.name) == len(digest):
                    shutil.rmtree(old, ignore_errors=True)
            return base / digest
    return None


def use_numba_cache_dir() -> Path | None:
    """Point numba's cache at `numba_cache_dir()` (numba reads `config.CACHE_DIR` when it caches)."""
    from numba.core import config
    d = numba_cache_dir()
    config.CACHE_DIR = str(d) if d is not None else ""
    return d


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
    a closed-loop tick (0.97 -> 0.55 us; bench/bench_lockstep.py, docs/experiments/speed.md; measured while the plain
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
NUMBA_CACHE = use_numba_cache_dir()
