"""The kernel cache is dropped when any source of the package changes (Numba alone would keep
a cached caller of an edited kernel)."""

import os

from quadsmc import kernel_cache


def _tree(tmp_path):
    (tmp_path / "a").mkdir()
    src = tmp_path / "a" / "law.py"
    src.write_text("x = 1\n")
    cache = tmp_path / "a" / "__pycache__"
    cache.mkdir()
    files = [cache / "law._k-1.py311.nbi", cache / "law._k-1.py311.1.nbc"]
    for f in files:
        f.write_bytes(b"cached")
    return src, files


def test_an_edit_anywhere_drops_every_cached_kernel(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    src, files = _tree(tmp_path)
    assert kernel_cache.refresh(tmp_path)  # no fingerprint yet: dropped
    assert not any(f.exists() for f in files)
    for f in files:
        f.write_bytes(b"cached again")
    assert not kernel_cache.refresh(tmp_path)  # nothing changed: kept
    assert all(f.exists() for f in files)
    src.write_text("x = 2\n")
    st = src.stat()
    os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert kernel_cache.refresh(tmp_path)
    assert not any(f.exists() for f in files)


def test_a_cache_kept_elsewhere_is_left_alone(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    _, files = _tree(tmp_path)
    assert not kernel_cache.refresh(tmp_path)
    assert all(f.exists() for f in files)
