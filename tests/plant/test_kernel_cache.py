"""The numba cache folder follows the sources: an edit anywhere in the packages a process runs
starts a fresh cache (numba's own check looks at the decorated function's file only), an
unchanged tree reuses it; importing a package sets nothing up."""

import importlib
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from plant import kernel_cache


@pytest.fixture
def packages(tmp_path, monkeypatch):
    """Two importable packages, `pkg_a` and `pkg_b`, and a fresh cache base; numba's and the
    environment's settings restored afterwards."""
    for name in ("pkg_a", "pkg_b"):
        (tmp_path / "src" / name / "sub").mkdir(parents=True)
        (tmp_path / "src" / name / "__init__.py").write_text(f"# {name}\n")
        (tmp_path / "src" / name / "sub" / "kernels.py").write_text("# kernels\n")
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    for variable in ("FCS_NUMBA_CACHE_BASE", "FCS_NUMBA_CACHE_PACKAGES"):
        monkeypatch.delenv(variable, raising=False)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(_numba_config(), "CACHE_DIR", _numba_config().CACHE_DIR)
    return tmp_path / "src"


def _numba_config() -> Any:
    """numba's configuration module (`numba.config`): its settings are made at run time, untyped."""
    return importlib.import_module("numba.core.config")


def _forget_parent(monkeypatch, base: Path) -> None:
    """As a new process tree: no folder inherited, the base given."""
    monkeypatch.delenv("FCS_NUMBA_CACHE_BASE")
    monkeypatch.delenv("FCS_NUMBA_CACHE_PACKAGES")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(base))


def test_an_edit_in_any_file_of_a_keyed_package_gives_a_new_folder_and_an_unchanged_tree_the_same(
    packages, monkeypatch
):
    base = Path(os.environ["NUMBA_CACHE_DIR"])
    first = kernel_cache.use_kernel_cache("pkg_a", "pkg_b")
    assert first.parent == base and first.is_dir()
    _forget_parent(monkeypatch, base)
    assert kernel_cache.use_kernel_cache("pkg_b", "pkg_a") == first
    (packages / "pkg_b" / "sub" / "kernels.py").write_text("# kernels, edited\n")
    _forget_parent(monkeypatch, base)
    second = kernel_cache.use_kernel_cache("pkg_a", "pkg_b")
    assert second != first and second.parent == base
    assert os.environ["NUMBA_CACHE_DIR"] == str(second)
    assert _numba_config().CACHE_DIR == str(second)


def test_a_package_outside_the_key_does_not_change_the_folder(packages, monkeypatch):
    base = Path(os.environ["NUMBA_CACHE_DIR"])
    first = kernel_cache.use_kernel_cache("pkg_a")
    (packages / "pkg_b" / "__init__.py").write_text("# pkg_b, edited\n")
    _forget_parent(monkeypatch, base)
    assert kernel_cache.use_kernel_cache("pkg_a") == first
    assert kernel_cache.source_digest("pkg_a") != kernel_cache.source_digest("pkg_b")


def test_a_child_keeps_a_parent_folder_keyed_over_its_packages_and_keys_its_own_otherwise(packages):
    parent = kernel_cache.use_kernel_cache("pkg_a", "pkg_b")
    assert kernel_cache.use_kernel_cache("pkg_a") == parent
    own = kernel_cache.use_kernel_cache("pkg_a", "pkg_b", "plant")
    assert own != parent and own.parent == parent.parent


def test_only_the_newest_versions_of_each_kind_stay_on_disk(packages, monkeypatch):
    base = Path(os.environ["NUMBA_CACHE_DIR"])
    other = kernel_cache.use_kernel_cache("pkg_b")
    folders = []
    for k in range(kernel_cache._KEEP + 2):
        (packages / "pkg_a" / "__init__.py").write_text(f"# version {k}\n")
        _forget_parent(monkeypatch, base)
        folders.append(kernel_cache.use_kernel_cache("pkg_a"))
        os.utime(folders[-1], (1_000_000 + k, 1_000_000 + k))  # distinct ages whatever the clock
    _forget_parent(monkeypatch, base)
    kernel_cache.use_kernel_cache("pkg_a")
    assert sorted(base.iterdir()) == sorted([*folders[-kernel_cache._KEEP :], other])


def test_not_a_package_is_one_clear_error(packages):
    with pytest.raises(ValueError, match="not an importable package"):
        kernel_cache.use_kernel_cache("no_such_package_here")


def test_importing_plant_sets_no_cache_up_and_a_child_inherits_the_parents_folder():
    ours = os.environ["NUMBA_CACHE_DIR"]  # the test session's, keyed as fcservice keys it
    code = (
        "import os, plant, plant.simulator; before = os.environ.get('NUMBA_CACHE_DIR'); "
        "from plant.kernel_cache import use_kernel_cache; print(before, use_kernel_cache('plant'))"
    )
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "FCS_NUMBA_"))}
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=clean)
    before, _ = child.stdout.split()
    assert before == "None"
    child = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=dict(os.environ)
    )
    assert [Path(p) for p in child.stdout.split()] == [Path(ours), Path(ours)]
