"""numba's cache does not notice an edited callee in another file; fits.spencer.jit_cache does."""
from __future__ import annotations

import types

from fits.spencer import jit_cache


def test_cache_of_a_dependent_is_dropped_when_a_dependency_changes(tmp_path):
    dependency = tmp_path / "kernel_dep.py"
    dependency.write_text("x = 1\n")
    dependent = tmp_path / "loops.py"
    dependent.write_text("")
    module = types.SimpleNamespace(__file__=str(dependency))
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    jit_cache.drop_if_changed(str(dependent), module)          # first stamp
    cached = [cache / "loops.run-10.py311.nbi", cache / "loops.run-10.py311.0.nbc"]
    other = cache / "kernel_dep.step-3.py311.nbi"
    for f in cached + [other]:
        f.write_text("compiled")
    jit_cache.drop_if_changed(str(dependent), module)          # unchanged: kept
    assert all(f.exists() for f in cached)
    dependency.write_text("x = 2\n")
    jit_cache.drop_if_changed(str(dependent), module)          # changed: dropped
    assert not any(f.exists() for f in cached) and other.exists()
