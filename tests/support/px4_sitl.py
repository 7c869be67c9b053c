"""Starting a PX4 SITL from a ``run`` script such as ``../shared/px4-sitl/run`` (``FCS_PX4_SITL``).

PX4 finds its modules as ``px4-<name>`` symbolic links beside its binary. A copy of the SITL
folder that lost those links keeps them as small text files, which its ``run`` script does
not repair (it only makes links that are missing), and PX4 then exits at boot with
``px4-param: Permission denied``. :func:`runnable_sitl` hands back a script that works either
way: the original when its links are links, otherwise a copy of it in a work folder beside
links made there to the original binary and ``etc``.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

__all__ = ["runnable_sitl"]


def runnable_sitl(run: Path, work: Path) -> Path:
    """A ``run`` script for ``run``'s SITL that boots, repaired under ``work`` when needed."""
    home = run.resolve().parent
    binary = home / "bin" / "px4"
    modules = [path for path in (home / "bin").glob("px4-*") if path.name != "px4-alias.sh"]
    if all(path.is_symlink() for path in modules):
        return run
    repaired = work / "px4-sitl"
    (repaired / "bin").mkdir(parents=True, exist_ok=True)
    for name in ["px4", *(path.name for path in modules)]:
        link = repaired / "bin" / name
        if not link.is_symlink():
            link.symlink_to(binary)
    shutil.copy(home / "bin" / "px4-alias.sh", repaired / "bin" / "px4-alias.sh")
    if not (repaired / "etc").exists():
        (repaired / "etc").symlink_to(home / "etc")
    script = repaired / "run"
    shutil.copy(run.resolve(), script)
    os.chmod(script, 0o755)
    return script
