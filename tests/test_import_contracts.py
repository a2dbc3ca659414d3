"""The import contracts bite (issue 21, part 4): each of the nine plausible violations a new
maintainer tried, planted one at a time in a copy of the tree, fails `lint-imports` — the
check `make check` runs. On the contracts before, only the first two failed."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from simulator.shared_data import REPO_ROOT

LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
VIOLATIONS = {
    "core -> controller.app.status": ("controller/core/battery.py", "import controller.app.status"),
    "controller.app.report -> simulator": (
        "controller/app/report.py",
        "import simulator.world.replay",
    ),
    "stores -> adapters": ("controller/stores/prices.py", "import controller.adapters.comed.feed"),
    "adapter -> control loop": (
        "controller/adapters/comed/feed.py",
        "import controller.app.control_loop",
    ),
    "adapter -> daemon": ("controller/adapters/systemd/notify.py", "import controller.daemon"),
    "adapter -> another adapter": (
        "controller/adapters/homeassistant/discovery.py",
        "import controller.adapters.comed.client",
    ),
    "core -> torch": ("controller/core/observation.py", "import torch"),
    "core -> requests": ("controller/core/prices.py", "import requests"),
    "simulator.world -> daemon": ("simulator/world/replay.py", "import controller.daemon"),
}


@pytest.fixture(scope="module")
def lint() -> None:
    if not LINT_IMPORTS.exists():
        pytest.skip(f"{LINT_IMPORTS} not installed (pip install -e '.[dev]')")


def _lint(tree: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"],
        cwd=tree,
        env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def _copy(tmp_path: Path) -> Path:
    tree = tmp_path / "tree"
    tree.mkdir()
    for name in ("controller", "simulator"):
        shutil.copytree(REPO_ROOT / name, tree / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO_ROOT / "pyproject.toml", tree)
    return tree


def test_the_tree_as_it_is_keeps_every_contract(lint: None, tmp_path: Path) -> None:
    result = _lint(_copy(tmp_path))
    assert result.returncode == 0, result.stdout[-2000:]


@pytest.mark.parametrize("violation", list(VIOLATIONS), ids=list(VIOLATIONS))
def test_each_violation_breaks_a_contract(lint: None, tmp_path: Path, violation: str) -> None:
    module, line = VIOLATIONS[violation]
    tree = _copy(tmp_path)
    with (tree / module).open("a") as file:
        file.write(f"\n{line}  # planted by the test\n")
    result = _lint(tree)
    assert result.returncode != 0, f"{violation}: no contract broke\n{result.stdout[-1500:]}"
    assert "BROKEN" in result.stdout
