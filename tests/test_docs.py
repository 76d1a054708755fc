"""The docs as a user meets them: the README (the front page) and every page of the site, in the
site's reading order. Their Python examples run as written, every shell command they document
runs as written, in order, in a scratch copy of the project (later commands read what earlier
ones wrote, as a user's would), and the site builds with warnings as errors (broken links and
references, bad markup) from the package's own definitions. Only budgets shrink (steps,
episodes, seconds, seeds, and the conditions and tests the planners play), by the substitutions
below; no flag is added that a user would not type.

The commands run in five parts of the site, each in a scratch copy of its own, so that the test
run's workers can run them side by side: the pages up to training; the learned controllers and
the protocols, which evaluate them; the experiments on the residual; the model-based
references; and Ray, the paper's reproduction, speed and reliability. A part reads nothing
another writes: a command that did would fail here, in a copy without it."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_trajectories import highd_recording

from carfollow.conditions import CONDITIONS

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def pages() -> list[Path]:
    """The README, then the site's hand-written pages in the order of its table of contents."""
    index = (DOCS / "index.md").read_text()
    names = []
    for tree in re.findall(r"```\{toctree\}\n(.*?)```", index, flags=re.S):
        names += [n.strip() for n in tree.splitlines() if n.strip() and not n.startswith(":")]
    files = [DOCS / f"{n}.md" for n in names if not n.startswith("generated/")]
    return [ROOT / "README.md", DOCS / "index.md", *files]


PAGES = pages()
BLOCKS = [
    (page, i, code)
    for page in PAGES
    for i, code in enumerate(re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S))
]


def test_every_page_is_in_the_table_of_contents_and_has_examples() -> None:
    written = {p for p in DOCS.glob("*.md")}
    assert written == set(PAGES[1:]), sorted(str(p.name) for p in written ^ set(PAGES[1:]))
    assert len(BLOCKS) >= 8


def test_the_front_page_links_resolve() -> None:
    # The site checks its own links when it builds; the README is read on its own (a forge, a
    # package index), so its links and pictures must name files of the project.
    text = (ROOT / "README.md").read_text()
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    assert len(targets) >= 15
    for target in targets:
        assert (ROOT / target).is_file(), target


def starts_ray(code: str) -> bool:
    """Whether an example may start a Ray instance: it uses Ray or RLlib (RLlib's ``build_algo``
    starts one, with its dashboard on port 8265, when none runs)."""
    return re.search(r"\b(ray|rllib)\b", code) is not None


# An example that starts Ray runs on the worker of the docs' Ray commands (xdist_group "ray"):
# beside them, its dashboard took the port of `ray start --head`'s, whose cluster then had none
# for `ray job submit`, and their `ray stop` would end its instance.
@pytest.mark.parametrize(
    ("page", "i", "code"),
    [pytest.param(p, i, c, marks=[pytest.mark.xdist_group("ray")] if starts_ray(c) else []) for p, i, c in BLOCKS],
    ids=[f"{p.name}-{i}" for p, i, _ in BLOCKS],
)
def test_docs_example_runs(page: Path, i: int, code: str) -> None:
    namespace: dict[str, object] = {}
    exec(compile("import gymnasium as gym\nimport carfollow\n" + code, f"{page.name} block {i}", "exec"), namespace)


# -- shell commands --------------------------------------------------------------------------

#: Budget substitutions (flag -> value): the same code paths at a fraction of the cost.
BUDGETS = {
    "--timesteps": "3000",
    "--eval-every": "1500",
    "--checkpoint-every": "1500",
    "--episodes": "1",
    "--duration": "150",
    "--seconds": "0.2",
    "--steps": "20000",
    "--followers": "3",
    "--reports": "2",
}
#: Loops over training seeds (five or ten) run two of them (the benchmark aggregates over seeds).
SEEDS = (r"for s in 0 1 2 3 4(?: 5 6 7 8 9)?;", "for s in 0 1;")
#: Commands that plan in every episode's steps get one: the oracle's budget grid (eight planners
#: in three conditions, which also runs in its first condition only) and the benchmarks with the
#: oracle and with the MPC (5, 9 and 16 min at one episode in every condition on a 2-core AVX2
#: machine), which also play the suite's first condition only (``--conditions``, as a user
#: picks conditions): the same code paths, a tenth of the planning.
ONE_EPISODE = ("baselines/oracle_budget.py", "--policies smc oracle ", "--policies smc mpc ")
#: The test protocols' command with the MPC among its policies (52 tests, 4.6 min of which for
#: the MPC on a 2-core AVX-512 machine) plays the cut-in tests only (``--protocols``, as a user
#: picks tests): the MPC through a target switch, every other policy and protocol in the other
#: protocol command of the page.
PLANNED_PROTOCOLS = ("carfollow protocol", " mpc ", "cut_in")
#: The documented build of the site.
SPHINX = "python -m sphinx -W --keep-going -b html docs docs/_build/html"
#: Commands that set up or are the test run itself, run by .ci/run before this test.
SETUP = ("pip install", "bash .ci/run", "cargo test --workspace --release && python3 -m pytest")
#: Commands that a test of their own runs as documented, with the install they document: the
#: site's build (test_the_site_builds_with_warnings_as_errors), not twice.
OWN_TEST = (SPHINX,)


#: The parts of the site whose commands run in a scratch copy each (the run's longest tests, which
#: its --durations report lists): every page not in a later part is in the first.
LATER_PARTS = {
    "learned": ("learned.md", "protocols.md"),
    "experiments": ("learned-experiments.md",),
    "model_based": ("model-based.md",),
    "machines": ("ray.md", "reproduction.md", "performance.md", "reliability.md"),
}
PARTS = {
    "learning": [p for p in PAGES if not any(p.name in names for names in LATER_PARTS.values())],
    **{part: [p for p in PAGES if p.name in names] for part, names in LATER_PARTS.items()},
}


def commands(pages: list[Path] = PAGES) -> list[str]:
    """Every command of the pages' ```bash blocks, in reading order, continuation lines joined."""
    out = []
    text = "\n".join(page.read_text() for page in pages)
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for cmd in block.replace("\\\n", " ").splitlines():
            cmd = " ".join(cmd.split())
            if cmd and not cmd.startswith("#"):
                out.append(cmd)
    return out


def shrink(cmd: str) -> str:
    for flag, value in BUDGETS.items():
        cmd = re.sub(rf"{flag} \S+", f"{flag} {value}", cmd)
    cmd = re.sub(*SEEDS, cmd)
    if any(name in cmd for name in ONE_EPISODE):
        cmd = re.sub(r"--episodes \S+", "--episodes 1", cmd)
        cmd = re.sub(r"--conditions (\S+)(?: (?!-)\S+)*", r"--conditions \1", cmd)
        if cmd.startswith("carfollow benchmark") and "--conditions" not in cmd:
            cmd += f" --conditions {next(iter(CONDITIONS))}"
    start, planner, protocols = PLANNED_PROTOCOLS
    if cmd.startswith(start) and planner in cmd and "--protocols" not in cmd:
        cmd += f" --protocols {protocols}"
    # criterion's own check mode: every benchmark compiled and run once, without the minutes of
    # measurement.
    if cmd.startswith("cargo bench"):
        cmd += " -- --test" if " -- " not in cmd else " --test"
    return cmd


def test_the_docs_document_their_commands_in_bash_blocks() -> None:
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
    # The site's build, and the front page's picture.
    assert f'pip install ".[docs]" && {SPHINX}' in cmds
    assert any(c.startswith("carfollow simulate") and "--gif docs/cut_in.gif" in c for c in cmds)
    # The shrinking rules still find what they shrink: the planners' commands, and the other
    # protocol command, which plays every protocol.
    protocols = [shrink(c) for c in cmds if c.startswith("carfollow protocol")]
    assert sum(c.endswith(f"--protocols {PLANNED_PROTOCOLS[2]}") for c in protocols) == 1, protocols
    assert any("--protocols" not in c for c in protocols), protocols
    assert sum(any(name in c for name in ONE_EPISODE) for c in cmds) == len(ONE_EPISODE), ONE_EPISODE


def test_the_parts_cover_every_page_once() -> None:
    assert sorted(p for part in PARTS.values() for p in part) == sorted(PAGES)
    assert all(len(PARTS[part]) == len(names) for part, names in LATER_PARTS.items())
    # Ray's commands stop every Ray process on the machine (`ray stop`): they share a worker with
    # the Ray tests (xdist_group "ray", here and in test_ray.py), never running beside them.
    assert [part for part, pages in PARTS.items() if any(c.startswith("ray ") for c in commands(pages))] == ["machines"]
    # So do the Python examples that may start Ray (their own instance, with its dashboard).
    assert [p.name for p, _, c in BLOCKS if starts_ray(c)] == ["ray.md"]


def scratch_copy(tmp_path: Path) -> Path:
    """What the commands read from the project: the scripts, the README and the docs' sources
    (which `baselines/benchmark.py --update-docs` rewrites and the docs build reads: the copy's,
    not ours)."""
    work = tmp_path / "project"
    work.mkdir()
    shutil.copytree(ROOT / "baselines", work / "baselines")
    shutil.copy(ROOT / "README.md", work / "README.md")
    shutil.copy(ROOT / "CHANGELOG.md", work / "CHANGELOG.md")
    shutil.copytree(DOCS, work / "docs", ignore=shutil.ignore_patterns("generated", "_build", "__pycache__"))
    # A clone's .gitignore (what `ray job submit --working-dir .` leaves out of the upload).
    shutil.copy(ROOT / ".gitignore", work / ".gitignore")
    # The cargo commands build the project's own crate (into its target directory, which the
    # test run has already built), and write their outputs into the scratch copy; the site's
    # configuration reference reads the crate's sources.
    for name in ("Cargo.toml", "Cargo.lock", "rust_core"):
        (work / name).symlink_to(ROOT / name)
    return work


@pytest.mark.parametrize(
    "part", [pytest.param(part, marks=[pytest.mark.xdist_group("ray")] if part == "machines" else []) for part in PARTS]
)
def test_every_documented_command_runs_as_documented(part: str, tmp_path: Path) -> None:
    pages = PARTS[part]
    work = scratch_copy(tmp_path)
    # A small recording in highD's layout for the README's import command (the dataset itself is
    # licensed, not shipped).
    (work / "data").mkdir()
    highd_recording(work / "data")
    target = os.environ.get("CARGO_TARGET_DIR", str(ROOT / "target"))
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "CARGO_TARGET_DIR": target}
    bin_dir = str(Path(sys.executable).parent)
    env["PATH"] = bin_dir + os.pathsep + env.get("PATH", "")
    cmds = commands(pages)
    ran = []
    try:
        for cmd in cmds:
            if any(cmd.startswith(s) for s in SETUP):
                # Only the part after the install runs here (the install is .ci/run's).
                if cmd.startswith("pip install") and "&&" in cmd:
                    cmd = cmd.split("&&", 1)[1].strip()
                else:
                    continue
            if cmd in OWN_TEST:
                continue
            run = shrink(cmd)
            r = subprocess.run(["bash", "-c", run], cwd=work, env=env, capture_output=True, text=True, timeout=1800)
            assert r.returncode == 0, (
                f"documented command failed: {cmd}\n(ran: {run})\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
            )
            ran.append(cmd)
    finally:
        if any(c.startswith("ray start") for c in cmds):
            # The README's cluster stops itself with its last command; also when one before fails.
            subprocess.run(["ray", "stop", "--force"], env=env, capture_output=True, check=False)
    assert len(ran) >= 4, ran


# -- the site --------------------------------------------------------------------------------


#: The import names of what the extras beyond the base install and `docs` bring (None: the base
#: install or the docs extra has it too). The documented build, `pip install ".[docs]"` and
#: sphinx, must not need any of them.
EXTRA_IMPORTS = {
    "stable-baselines3": "stable_baselines3",
    "torch": "torch",
    "rich": "rich",
    "tqdm": None,
    "pyyaml": None,  # MyST's own dependency
    "tensorboard": "tensorboard",
    "rliable": "rliable",
    "pandas": "pandas",
    "highway-env": "highway_env",
    "eclipse-sumo": "sumo",
    "libsumo": "libsumo",
    "pettingzoo": "pettingzoo",
    "ray": "ray",
}
#: A sitecustomize that makes the extras' packages unimportable (their names in
#: CARFOLLOW_BLOCKED), as in an install of the docs extra alone.
WITHOUT_EXTRAS = """
import importlib.abc, os, sys
blocked = set(os.environ["CARFOLLOW_BLOCKED"].split(","))
class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in blocked:
            raise ImportError(f"No module named {name!r} (not in the docs extra)")
sys.meta_path.insert(0, NotInstalled())
"""


def extras_beyond_docs() -> set[str]:
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    names = set()
    for extra in ("rl", "bench", "sumo", "marl", "ray"):
        for req in extras[extra]:
            name = re.split(r"[\[<>=!~ ]", req, maxsplit=1)[0].lower()
            if name != "carfollow":
                names.add(name)
    return names


def test_the_site_builds_with_warnings_as_errors(tmp_path: Path) -> None:
    # The documented build, as documented, with the install it documents (the docs extra: the
    # optional extras' packages cannot be imported), in a scratch copy of the project (the
    # generated pages go to its docs/generated).
    assert extras_beyond_docs() == set(EXTRA_IMPORTS), "name the import of every extra's requirement"
    work = scratch_copy(tmp_path)
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(WITHOUT_EXTRAS)
    blocked = ",".join(sorted(m for m in EXTRA_IMPORTS.values() if m))
    path = os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "PYTHONPATH": path, "CARFOLLOW_BLOCKED": blocked}
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    r = subprocess.run(["bash", "-c", SPHINX], cwd=work, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-5000:]
    out = work / "docs" / "_build" / "html"
    import carfollow

    for env_id in carfollow.ENV_IDS:
        page = out / "generated" / "envs" / f"{env_id.split('/')[1].lower()}.html"
        html = page.read_text()
        # Gymnasium's template, every section, and the rendered episode.
        for section in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State",
                        "Episode End", "Arguments", "Version History"):  # fmt: skip
            assert f">{section}<" in html, (env_id, section)
        assert ".gif" in html, env_id
    # The generated pages' examples run too.
    for page in sorted((work / "docs" / "generated").rglob("*.md")):
        for i, code in enumerate(re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)):
            exec(compile("import gymnasium as gym\nimport carfollow\n" + code, f"{page.name} block {i}", "exec"), {})
    reference = (out / "generated" / "configuration.html").read_text()
    assert "vehicle.mass" in reference and "[50, 100000]" in reference
    assert (out / "api.html").read_text().count('class="sig-name descname"') > 50
