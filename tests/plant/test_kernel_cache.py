"""The numba cache folder follows the sources: an edit anywhere starts a fresh cache (numba's own
check looks at the decorated function's file only), an unchanged tree reuses it."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from plant import kernel_cache


@pytest.fixture
def sources(tmp_path, monkeypatch):
    files = [tmp_path / "src" / name for name in ("a.py", "b.py")]
    for path in files:
        path.parent.mkdir(exist_ok=True)
        path.write_text(f"# {path.name}\n")
    monkeypatch.setattr(kernel_cache, "_sources", lambda: files)
    monkeypatch.setenv("FCS_NUMBA_CACHE_BASE", str(tmp_path / "cache"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", "")
    import numba

    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)  # restored afterwards
    return files


def test_an_edit_in_any_file_gives_a_new_folder_and_an_unchanged_tree_the_same(sources):
    first = kernel_cache.use_source_keyed_cache()
    assert kernel_cache.use_source_keyed_cache() == first
    sources[1].write_text("# b.py, edited\n")
    second = kernel_cache.use_source_keyed_cache()
    assert second != first and second.parent == first.parent
    assert os.environ["NUMBA_CACHE_DIR"] == str(second)
    import numba

    assert numba.config.CACHE_DIR == str(second)


def test_only_the_newest_versions_stay_on_disk(sources):
    folders = []
    for k in range(kernel_cache._KEEP + 2):
        sources[0].write_text(f"# version {k}\n")
        folders.append(kernel_cache.use_source_keyed_cache())
        os.utime(folders[-1], (1_000_000 + k, 1_000_000 + k))  # distinct ages whatever the clock
    kernel_cache.use_source_keyed_cache()
    left = sorted(p for p in folders[0].parent.iterdir())
    assert left == sorted(folders[-kernel_cache._KEEP:])


def test_a_child_process_of_the_service_uses_the_same_folder():
    code = "import os, plant; print(os.environ['NUMBA_CACHE_DIR'])"
    ours = os.environ["NUMBA_CACHE_DIR"]
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env=dict(os.environ))
    assert Path(child.stdout.strip()) == Path(ours)
