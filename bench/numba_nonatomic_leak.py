"""Minimal reproduction (for an upstream numba report): with `_disable_atomicity` every NRT meminfo leaks.

    python bench/numba_nonatomic_leak.py [--calls 20000]

numba's `numba.core.runtime.nrtdynmod._disable_atomicity` (its switch for measuring the cost of atomic
reference counts; see numba issue #9393) builds `nrt_atomic_add/sub` as a load, an add/sub and a store,
but returns the OLD count where the atomic version returns the NEW one.  `NRT_decref` frees a meminfo
when the returned count is zero, which then never happens: every array a compiled function receives
from Python (one meminfo per array argument, per call) or allocates is never freed.

Each case runs in a fresh process (the switch acts only before numba builds its runtime) and calls
`f(a, b, np.zeros(100))` --calls times; printed per call: NRT meminfos alive (numba's own counters,
NUMBA_NRT_STATS=1) and resident memory.  Expected (numba 0.68.1): `atomic` 0 and ~0 B; `non-atomic`
3 meminfos and ~1 kB (the fresh 800-byte array is never freed); `non-atomic, fixed` (the count
functions rebuilt to return the new value, as sim/__init__.py does) 0 and ~0 B.

The issue-21 report blamed tuples of arrays (`Flight.tick` takes four): tuples have nothing to do with
it, any array argument leaks; this script takes no tuple.  Needs only numpy and numba.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys

CHILD = r"""
import gc, os, sys
mode, n = sys.argv[1], int(sys.argv[2])
from numba.core.runtime import nrtdynmod
if mode != "atomic":
    nrtdynmod._disable_atomicity = 1
if mode == "fixed":
    from llvmlite import ir
    def inc_dec(module, op, ordering):
        t = nrtdynmod._word_type
        fn = ir.Function(module, ir.FunctionType(t, [t.as_pointer()]), name="nrt_atomic_" + op)
        b = ir.IRBuilder(fn.append_basic_block())
        new = getattr(b, op)(b.load(fn.args[0]), ir.Constant(t, 1))
        b.store(new, fn.args[0])
        b.ret(new)                       # the NEW count, as the atomic version returns
        return fn
    nrtdynmod._define_atomic_inc_dec = inc_dec
import numpy as np
from numba import njit
from numba.core.runtime import rtsys

@njit
def f(a, b, c):
    c[0] = a[0] + b[0]
    return c[0]

def rss():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

def live():
    s = rtsys.get_allocation_stats()
    return s.mi_alloc - s.mi_free

a, b = np.ones(3), np.ones(3)
for _ in range(1000):
    f(a, b, np.zeros(100))
gc.collect()
r0, m0 = rss(), live()
for _ in range(n):
    f(a, b, np.zeros(100))
gc.collect()
print(f"{(live() - m0) / n:.2f} {(rss() - r0) / n:.0f}")
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    n = ap.parse_args().calls
    import numba
    import numpy as np
    print(f"numba {numba.__version__}, numpy {np.__version__}, Python {sys.version.split()[0]}; {n} calls")
    env = {**os.environ, "NUMBA_NRT_STATS": "1"}
    for mode, label in (("atomic", "atomic (numba's default)"), ("nonatomic", "non-atomic (_disable_atomicity=1)"),
                        ("fixed", "non-atomic, fixed")):
        out = subprocess.run([sys.executable, "-c", CHILD, mode, str(n)], env=env, capture_output=True, text=True)
        if out.returncode:
            print(f"{label}: failed: {out.stderr.strip().splitlines()[-1:]}")
            continue
        mi, rss = out.stdout.split()
        print(f"{label:36s} meminfos alive {mi:>5s} per call   RSS {rss:>6s} B per call")
    return 0


if __name__ == "__main__":
    sys.exit(main())
