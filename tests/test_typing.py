"""The shipped type information stays honest: the stub matches the extension module and the
package type-checks strictly."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import carfollow

ROOT = Path(__file__).resolve().parent.parent


def test_stub_matches_the_extension_module() -> None:
    out = subprocess.run([sys.executable, "-m", "mypy.stubtest", "carfollow._core"], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_package_type_checks_strictly() -> None:
    out = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_py_typed_ships() -> None:
    assert (Path(carfollow.__file__).parent / "py.typed").exists()


def test_python_sources_are_lint_clean() -> None:
    for cmd in (["check"], ["format", "--check"]):
        out = subprocess.run(
            [sys.executable, "-m", "ruff", *cmd, "envs", "tests", "baselines", "docs"],
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        assert out.returncode == 0, out.stdout + out.stderr
