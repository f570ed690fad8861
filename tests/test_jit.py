"""Where the compiled kernels are kept (flowsim_core/jit.py): a folder named by the sources, so that
a kernel compiled with a function of another file is never reused once that file has changed."""

import os
import time
from pathlib import Path

import numba

from flowsim_core import jit


def test_the_stamp_follows_every_source_file(tmp_path):
    (tmp_path / "sub").mkdir()
    a, b = tmp_path / "a.py", tmp_path / "sub" / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    (tmp_path / "notes.txt").write_text("not a source")
    first = jit.source_stamp([tmp_path])
    assert jit.source_stamp([tmp_path]) == first
    (tmp_path / "notes.txt").write_text("still not a source, longer")
    assert jit.source_stamp([tmp_path]) == first
    b.write_text("y = 3\n")  # the same size: its modification time tells
    st = b.stat()
    os.utime(b, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    second = jit.source_stamp([tmp_path])
    assert second != first
    a.write_text("x = 10\n")  # another size
    assert jit.source_stamp([tmp_path]) not in (first, second)


def test_the_kernels_are_cached_in_the_folder_of_these_sources():
    assert jit.KERNEL_CACHE is not None
    assert numba.config.CACHE_DIR == jit.KERNEL_CACHE
    folder = Path(jit.KERNEL_CACHE)
    assert folder.name == f"flowsim-kernels-{jit.source_stamp()}" and folder.is_dir()
    given = os.environ.get("NUMBA_CACHE_DIR")  # the tests' workers each set their own
    if given:
        assert folder.parent == Path(given)


def test_other_sources_folders_are_removed_once_stale(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    old, recent = tmp_path / "flowsim-kernels-0000000000000000", tmp_path / "flowsim-kernels-1111111111111111"
    for folder in (old, recent):
        folder.mkdir()
        (folder / "k.nbi").write_bytes(b"")
    hour_ago = time.time() - jit.STALE_S - 60  # `recent` is as a process started lately left it
    os.utime(old, (hour_ago, hour_ago))
    mine = Path(jit.kernel_cache())
    assert mine.parent == tmp_path and mine.is_dir()
    assert not old.exists() and recent.exists()  # a folder written to lately may be another process's
