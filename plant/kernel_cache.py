"""Where numba keeps the compiled kernels: a folder per version of the sources they come from.

numba's own cache (``@njit(cache=True)``) is checked against the file of the decorated function
only; a kernel that calls a kernel of another file (the laws call `fuzzy`, `rbf`, `fractional`,
`bc` and `plant.frames` cores) would go on running stale machine code after that other file
changed. Keying the folder by a hash of every source file of the packages whose kernels a
process runs makes any edit start a fresh cache, and an unchanged install reuses its cache from
process to process.

Importing a package does none of this: the entry points call `use_kernel_cache` before they
import their first kernel, each naming the packages it runs — ``fcplant`` ``("plant",)``,
``fcservice`` ``("fcservice", "plant")`` (the laws' kernels call ``plant.frames``), the test
session and the Docker build the same. A package is found by its importable name, so this
module knows of no other package's files. A child process started by an entry point keeps its
parent's folder when the parent keyed it over every package the child names (a service's
plants, the processes the tests start), so the kernels compiled once serve them all. A script
importing the kernels without an entry point gets numba's default (per-file check) unless it
calls `use_kernel_cache` first.

``NUMBA_CACHE_DIR``, when set, is the base folder (the Docker image sets it); else the user's
cache folder. The folders are ``<base>/<packages>-<hash>``; the newest few of each kind stay.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import sys
from pathlib import Path

__all__ = ["source_digest", "use_kernel_cache"]

_KEEP = 3  # source versions whose caches stay on disk per kind (a developer switching branches)
# Set by the first entry point of a process tree, read by its children:
_BASE = "FCS_NUMBA_CACHE_BASE"  # the base folder the user gave (or the default)
_PACKAGES = "FCS_NUMBA_CACHE_PACKAGES"  # the packages NUMBA_CACHE_DIR is keyed over, space-separated


def _package_folders(package: str) -> list[Path]:
    spec = importlib.util.find_spec(package)  # a top-level name: found without being imported
    if spec is None or not spec.submodule_search_locations:
        raise ValueError(f"{package!r} is not an importable package")
    return [Path(folder) for folder in spec.submodule_search_locations]


def source_digest(package: str) -> str:
    """The sha256 (hex) of every ``.py`` file of an importable top-level package: its relative
    paths and contents, in a fixed order."""
    digest = hashlib.sha256()
    for folder in _package_folders(package):
        for path in sorted(folder.rglob("*.py")):
            digest.update(path.relative_to(folder).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _base() -> Path:
    base = os.environ.get(_BASE) or os.environ.get("NUMBA_CACHE_DIR")
    if base:
        return Path(base)
    cache_home = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache_home) / "fcservice" / "numba"


def _inherited(packages: set[str]) -> Path | None:
    """The parent's folder, when it was keyed over at least these packages."""
    folder = os.environ.get("NUMBA_CACHE_DIR")
    keyed = set(os.environ.get(_PACKAGES, "").split())
    return Path(folder) if folder and os.environ.get(_BASE) and packages <= keyed else None


def _prune(base: Path, kind: str) -> None:
    """Leave only the `_KEEP` most recently used folders of this kind."""
    versions = sorted(
        (p for p in base.iterdir() if p.is_dir() and p.name.rpartition("-")[0] == kind),
        key=lambda p: p.stat().st_mtime,
        reverse=True,
    )
    for stale in versions[_KEEP:]:
        shutil.rmtree(stale, ignore_errors=True)


def use_kernel_cache(*packages: str) -> Path:
    """Point numba's cache at a folder keyed by the sources of `packages` (importable top-level
    names, e.g. ``"plant"``); returns that folder. Call it before the first kernel is imported."""
    if not packages:
        raise ValueError("name at least one package whose kernels this process runs")
    folder = _inherited(set(packages))
    if folder is None:
        names = sorted(set(packages))
        digest = hashlib.sha256("".join(source_digest(name) for name in names).encode())
        kind = "+".join(names)
        base = _base()
        folder = base / f"{kind}-{digest.hexdigest()[:16]}"
        # a child process inherits these: the base stays what the user gave
        os.environ[_BASE] = str(base)
        os.environ[_PACKAGES] = " ".join(names)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            os.utime(folder)
            _prune(base, kind)
        except OSError:
            pass  # a read-only cache folder: numba then compiles in every process and says so
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    if "numba" in sys.modules:  # imported before us: its configuration was read already
        sys.modules["numba"].config.CACHE_DIR = str(folder)
    return folder
