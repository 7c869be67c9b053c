"""Where numba keeps the compiled kernels of `plant` and `fcservice`: a folder per version of
their sources.

numba's own cache (``@njit(cache=True)``) is checked against the file of the decorated function
only; a kernel that calls a kernel of another file (the laws call `fuzzy`, `rbf`, `fractional`,
`bc` cores) would go on running stale machine code after that other file changed. Keying the
folder by a hash of every source file of both packages makes any edit start a fresh cache, and
an installed, unchanged package reuses its cache from process to process.

`use_source_keyed_cache` runs when `plant` is imported (`fcservice` imports `plant` first), before
the first kernel is decorated. ``NUMBA_CACHE_DIR``, when set, is the base folder (the Docker
image sets it); else the user's cache folder.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

__all__ = ["use_source_keyed_cache"]

_KEEP = 3  # source versions whose caches stay on disk (a developer switching branches)


def _sources() -> list[Path]:
    here = Path(__file__).resolve().parent
    packages = [here, here.parent / "fcservice"]
    return sorted(path for package in packages if package.is_dir() for path in package.rglob("*.py"))


def _base() -> Path:
    base = os.environ.get("FCS_NUMBA_CACHE_BASE") or os.environ.get("NUMBA_CACHE_DIR")
    if base:
        return Path(base)
    cache_home = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache_home) / "fcservice" / "numba"


def use_source_keyed_cache() -> Path:
    """Point numba's cache at ``<base>/<hash of the sources>``; returns that folder."""
    digest = hashlib.sha256()
    for path in _sources():
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    base = _base()
    folder = base / digest.hexdigest()[:16]
    # a child process inherits NUMBA_CACHE_DIR; the base stays what the user gave
    os.environ.setdefault("FCS_NUMBA_CACHE_BASE", str(base))
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    if "numba" in sys.modules:  # imported before us: its configuration was read already
        sys.modules["numba"].config.CACHE_DIR = str(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        os.utime(folder)
        versions = sorted((p for p in base.iterdir() if p.is_dir() and len(p.name) == 16),
                          key=lambda p: p.stat().st_mtime, reverse=True)
        for stale in versions[_KEEP:]:
            shutil.rmtree(stale, ignore_errors=True)
    except OSError:
        pass  # a read-only cache folder: numba then compiles in every process and says so
    return folder
