"""The README as a user meets it: its Python examples run as written, and every shell command it
documents runs as written, in order, in a scratch copy of the project (later commands read what
earlier ones wrote, as a user's would). Only budgets shrink (steps, episodes, seconds, seeds),
by the substitutions below; no flag is added that a user would not type."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_trajectories import highd_recording

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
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


# -- shell commands --------------------------------------------------------------------------

#: Budget substitutions (flag -> value): the same code paths at a fraction of the cost.
BUDGETS = {
    "--timesteps": "3000",
    "--eval-every": "1500",
    "--checkpoint-every": "1500",
    "--episodes": "2",
    "--duration": "150",
    "--seconds": "0.2",
    "--steps": "20000",
    "--followers": "3",
    "--reports": "2",
}
#: Loops over training seeds run two of them (the benchmark aggregates over seeds).
SEEDS = ("for s in 0 1 2 3 4;", "for s in 0 1;")
#: Commands that set up or are the test run itself, run by .ci/run before this test.
SETUP = ("pip install", "bash .ci/run", "cargo test --workspace --release && python3 -m pytest")


def commands() -> list[str]:
    """Every command of the README's ```bash blocks, continuation lines joined."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", README, flags=re.S):
        for cmd in block.replace("\\\n", " ").splitlines():
            cmd = " ".join(cmd.split())
            if cmd and not cmd.startswith("#"):
                out.append(cmd)
    return out


def shrink(cmd: str) -> str:
    for flag, value in BUDGETS.items():
        cmd = re.sub(rf"{flag} \S+", f"{flag} {value}", cmd)
    cmd = cmd.replace(*SEEDS)
    # criterion's own check mode: every benchmark compiled and run once, without the minutes of
    # measurement.
    if cmd.startswith("cargo bench"):
        cmd += " -- --test" if " -- " not in cmd else " --test"
    return cmd


def test_the_readme_documents_its_commands_in_bash_blocks() -> None:
    cmds = commands()
    assert any(c.startswith("carfollow benchmark") for c in cmds)
    assert any(c.startswith("carfollow platoon") for c in cmds)
    assert any(c.startswith("carfollow traffic") for c in cmds)
    assert any("train.py" in c for c in cmds)
    assert any("train_rllib.py" in c and "--multi-agent" in c for c in cmds)
    assert any(c.startswith("python baselines/sweep.py") for c in cmds)
    assert any("ray job submit" in c for c in cmds) and any(c.startswith("ray start --head") for c in cmds)
    # The two commands of the quick start.
    assert "pip install . && carfollow reproduce --out results" in cmds
    assert "cargo test --workspace --release && python3 -m pytest" in cmds


def test_every_readme_command_runs_as_documented(tmp_path: Path) -> None:
    work = tmp_path / "project"
    work.mkdir()
    # What the commands read from the project: the scripts and the README (which
    # `baselines/benchmark.py --update-readme` rewrites: the copy's, not ours).
    shutil.copytree(ROOT / "baselines", work / "baselines")
    shutil.copy(ROOT / "README.md", work / "README.md")
    # A clone's .gitignore (what `ray job submit --working-dir .` leaves out of the upload).
    shutil.copy(ROOT / ".gitignore", work / ".gitignore")
    # The cargo commands build the project's own crate (into its target directory, which the
    # test run has already built), and write their outputs into the scratch copy.
    for name in ("Cargo.toml", "Cargo.lock", "rust_core"):
        (work / name).symlink_to(ROOT / name)
    # A small recording in highD's layout for the README's import command (the dataset itself is
    # licensed, not shipped).
    (work / "data").mkdir()
    highd_recording(work / "data")
    target = os.environ.get("CARGO_TARGET_DIR", str(ROOT / "target"))
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "CARGO_TARGET_DIR": target}
    bin_dir = str(Path(sys.executable).parent)
    env["PATH"] = bin_dir + os.pathsep + env.get("PATH", "")
    ran = []
    try:
        for cmd in commands():
            if any(cmd.startswith(s) for s in SETUP):
                # Only the part after the install runs here (the install is .ci/run's).
                if cmd.startswith("pip install") and "&&" in cmd:
                    cmd = cmd.split("&&", 1)[1].strip()
                else:
                    continue
            run = shrink(cmd)
            r = subprocess.run(["bash", "-c", run], cwd=work, env=env, capture_output=True, text=True, timeout=1800)
            assert r.returncode == 0, (
                f"README command failed: {cmd}\n(ran: {run})\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
            )
            ran.append(cmd)
    finally:
        if any(c.startswith("ray start") for c in commands()):
            # The README's cluster stops itself with its last command; also when one before fails.
            subprocess.run(["ray", "stop", "--force"], env=env, capture_output=True, check=False)
    assert len(ran) >= 10, ran
