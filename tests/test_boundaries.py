"""The import rules of docs/architecture.md, checked on the source itself."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# What fcservice may use of plant outside evaluation and the demo: pure, simulator-free pieces.
SHARED = {"plant.frames", "plant.signals", "plant.scenario", "plant.link", "plant.kernel_cache"}
MAY_IMPORT_SIMULATOR = ("fcservice/evaluation/", "fcservice/campaign/", "fcservice/demo.py", "fcservice/bench")


def imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", sources("plant"), ids=lambda p: str(p.relative_to(ROOT)))
def test_plant_never_imports_fcservice(path):
    assert not {m for m in imports(path) if m.split(".")[0] == "fcservice"}


@pytest.mark.parametrize("path", sources("fcservice"), ids=lambda p: str(p.relative_to(ROOT)))
def test_fcservice_uses_only_the_shared_plant_modules(path):
    relative = path.relative_to(ROOT).as_posix()
    if relative.startswith(MAY_IMPORT_SIMULATOR):
        return
    plant_modules = {m for m in imports(path) if m.split(".")[0] == "plant"}
    allowed = {m for m in plant_modules if any(m == s or m.startswith(s + ".") for s in SHARED)}
    allowed |= {"plant"} if any(m.startswith("plant.") for m in allowed) else set()
    assert plant_modules <= allowed, f"{relative} imports {sorted(plant_modules - allowed)}"


@pytest.mark.parametrize("path", sources("fcservice/control"), ids=lambda p: str(p.relative_to(ROOT)))
def test_controller_library_is_pure(path):
    forbidden = {"asyncio", "socket", "time", "os", "pymavlink", "aiomqtt", "random", "threading"}
    used = {m.split(".")[0] for m in imports(path)}
    assert not used & forbidden
    plant_modules = {m for m in imports(path) if m.startswith("plant")}
    assert all(m == "plant.frames" or m.startswith("plant.frames.") for m in plant_modules)


# What the command lines may not import before a command runs: the numerics and the link.
HEAVY = ("numpy", "numba", "scipy", "matplotlib", "pymavlink", "asyncio")


def imported_by(arguments: list[str]) -> set[str]:
    """The top-level packages a fresh interpreter imports running `arguments` (-X importtime)."""
    done = subprocess.run([sys.executable, "-X", "importtime", *arguments], capture_output=True, text=True,
                          check=True)
    lines = [line.split("|")[-1] for line in done.stderr.splitlines() if line.startswith("import time:")]
    return {line.strip().split(".")[0] for line in lines[1:]}  # the first line is the header


@pytest.mark.parametrize("package", ["fcservice", "plant"])
def test_the_commands_help_imports_none_of_the_numerics(package):
    assert not imported_by(["-m", package, "--help"]) & set(HEAVY)


def test_importing_the_packages_imports_none_of_the_numerics():
    assert not imported_by(["-c", "import fcservice, plant"]) & set(HEAVY)


#: The layers of fcservice, lowest first: a module may import its own layer and those below.
LAYERS = (
    ("fcservice.control",),
    ("fcservice.guidance", "fcservice.setpoint", "fcservice.flightlog"),
    ("fcservice.evaluation", "fcservice.campaign"),
    ("fcservice.service",),
)


def _layer(module: str) -> int | None:
    for level, names in enumerate(LAYERS):
        if any(module == name or module.startswith(name + ".") for name in names):
            return level
    return None


@pytest.mark.parametrize("path", sources("fcservice"), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_layer_imports_one_above_it(path):
    own = _layer(".".join(path.relative_to(ROOT).with_suffix("").parts))
    if own is None:
        return  # the entry points (cli, demo, bench) sit above every layer
    above = {m for m in imports(path) if (level := _layer(m)) is not None and level > own}
    assert not above, f"{path.relative_to(ROOT)} imports {sorted(above)} from a layer above it"
