"""The lint list `.ci/run` holds to ruff and mypy names files that exist (a renamed file would
silently leave the check)."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_file_the_lint_list_names_exists() -> None:
    clean = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["fcservice"]["lint-clean"]
    assert clean and all((ROOT / path).is_file() for path in clean)
