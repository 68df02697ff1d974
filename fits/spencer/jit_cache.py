"""Keep numba's on-disk cache honest across files.

numba invalidates a cached function only when the file that defines it changes, not when a
compiled function it calls from another file does. A kernel edited in fits/spencer/kernel.py
would then still run, inlined in its old form, inside fits/model/damper.py's and the vehicle's cached
loops, and give old numbers next to new ones. `drop_if_changed` is called at import by each
module whose kernels call into another file's: it stamps the dependencies' source hash and
deletes the module's cache files when the hash differs.
"""
from __future__ import annotations

import hashlib
from pathlib import Path
from types import ModuleType


def _cache_dir(source_file: Path) -> Path:
    try:                     # numba's own choice (in-tree __pycache__, NUMBA_CACHE_DIR, ...)
        from numba.core.caching import CacheImpl
        for locator in CacheImpl._locator_classes:
            found = locator.from_function(None, str(source_file))
            if found is not None:
                return Path(found.get_cache_path())
    except Exception:        # noqa: BLE001 - private API; fall back to numba's default
        pass
    return source_file.parent / "__pycache__"


def drop_if_changed(dependent_file: str, *dependencies: ModuleType) -> None:
    """Delete `dependent_file`'s numba cache if any dependency's source changed since the
    cache was written."""
    src = Path(dependent_file).resolve()
    digest = hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in dependencies))
    stamp_file = _cache_dir(src) / f"{src.stem}.dependencies-stamp"
    stamp = digest.hexdigest()
    try:
        if stamp_file.read_text() == stamp:
            return
    except OSError:
        pass
    try:
        for old in stamp_file.parent.glob(f"{src.stem}.*.nb[ic]"):
            old.unlink(missing_ok=True)
        stamp_file.parent.mkdir(parents=True, exist_ok=True)
        stamp_file.write_text(stamp)
    except OSError:          # read-only install: numba then caches elsewhere or not at all
        pass
