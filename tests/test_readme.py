"""The README's Python examples run as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.S)


def test_readme_has_examples() -> None:
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("block", range(len(BLOCKS)))
def test_readme_example_runs(block: int) -> None:
    namespace: dict[str, object] = {}
    exec(
        compile("import gymnasium as gym\nimport carfollow\n" + BLOCKS[block], f"README block {block}", "exec"),
        namespace,
    )
