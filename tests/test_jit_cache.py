"""The numba cache folder follows the kernels' source, so edits never reuse stale code."""

import os

import numba

from flexarm import _jit


def test_cache_folder_is_keyed_by_kernel_sources():
    h = _jit.kernel_source_hash()
    assert len(h) == 16
    assert numba.config.CACHE_DIR.endswith(h)
    assert os.path.basename(numba.config.CACHE_DIR) == h


def test_hash_changes_with_any_kernel_source(tmp_path, monkeypatch):
    # copy the kernel sources, edit one, and the key changes
    src = os.path.dirname(_jit.__file__)
    for name in _jit.KERNEL_SOURCES:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(open(os.path.join(src, name), "rb").read())
    monkeypatch.setattr(_jit, "__file__", str(tmp_path / "_jit.py"))
    before = _jit.kernel_source_hash()
    with open(tmp_path / "arm" / "kernel.py", "a") as fh:
        fh.write("\n# edited\n")
    assert _jit.kernel_source_hash() != before
