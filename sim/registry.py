"""The project's registries by discovery: one module per entry (a mission kind, an effect, a reader), the entry a
module-level constant (`KIND`, `EFFECT`, `READER`) named after its file.  Adding one is adding its module."""
from __future__ import annotations

import importlib
import pkgutil
from typing import Callable


def discover(package: str, path, attr: str, kind: type, skip=frozenset(), order: Callable = lambda e: e.name) -> dict:
    """Every `attr` (an instance of `kind`) of the modules of `package` found on `path` (its `__path__`), in
    `order` (a stable sort of the modules' alphabetical order), by name.  Modules in `skip` or starting with
    `_` are helpers; any other module that declares none, or one named other than its file, is refused
    (ImportError naming it): a misnamed or forgotten entry never goes missing silently."""
    found = []
    for m in pkgutil.iter_modules(path):
        if m.name in skip or m.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{package}.{m.name}")
        entry = getattr(mod, attr, None)
        if not isinstance(entry, kind):
            raise ImportError(f"{package}.{m.name} declares no {attr} (a {kind.__module__}.{kind.__name__})")
        if entry.name != m.name:
            raise ImportError(f"{package}.{m.name} declares {attr.lower()} '{entry.name}': name it after its file")
        found.append(entry)
    found.sort(key=order)
    return {e.name: e for e in found}
