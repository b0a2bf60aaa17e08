"""numba's cache is keyed by the whole package's sources (sim/__init__.py `numba_cache_dir`).

numba invalidates a cached function only when its own file changes; a global compiled in from another
module (a `sim/layout.py` index) is not seen.  Merging a new parameter slot left a cached mixer reading
past the parameter vector (heap corruption, flights that never left the floor), so the cache folder is
one per digest of every source of the package.
"""
import sim
from numba.core import config


def _package(root, layout="A = 1\n"):
    (root / "control").mkdir(parents=True, exist_ok=True)
    (root / "layout.py").write_text(layout)
    (root / "control" / "mixer.py").write_text("from pkg.layout import A\n")
    return root


def test_the_digest_changes_with_a_global_another_module_compiles_in(tmp_path):
    root = _package(tmp_path / "pkg")
    d0 = sim.source_digest(root)
    assert sim.source_digest(root) == d0                      # the same sources, the same folder
    _package(root, "A = 2\n")                                # only layout.py changed, not mixer.py
    assert sim.source_digest(root) != d0
    _package(root)
    assert sim.source_digest(root) == d0
    (root / "control" / "mixer.py").rename(root / "control" / "mixer2.py")
    assert sim.source_digest(root) != d0                      # a renamed module is another package


def test_numba_caches_this_package_in_its_digest_folder():
    assert sim.NUMBA_CACHE is not None
    assert sim.NUMBA_CACHE.name == sim.source_digest()
    assert config.CACHE_DIR == str(sim.NUMBA_CACHE)


def test_the_folders_of_other_digests_are_removed(tmp_path, monkeypatch):
    monkeypatch.setenv("QBALL_NUMBA_CACHE", str(tmp_path))
    old = tmp_path / "0123456789abcdef"
    (old / "sub").mkdir(parents=True)
    keep = tmp_path / "notes"                                 # not a digest folder: left alone
    keep.mkdir()
    d = sim.numba_cache_dir()
    assert d == tmp_path / sim.source_digest() and d.is_dir()
    assert not old.exists() and keep.exists()
