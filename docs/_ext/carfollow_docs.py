"""Pages generated from the installed package when the docs are built, so that they cannot
drift from it: the configuration reference (``config_reference``) and one page per registered
env id in Gymnasium's template, with its spaces, reward, starting state and episode end read
from the env itself and its episode rendered by ``carfollow simulate --gif``.

Only the prose of each id (what it is, its version history) is written here by hand.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
from pathlib import Path
from typing import Any

import config_reference
import gymnasium as gym

import carfollow
from carfollow import _core
from carfollow.cli import main as carfollow_main

HERE = Path(__file__).resolve().parent.parent
OUT = HERE / "generated"

#: The prose of each id: (description, starting state, version history).
ENV_DOCS: dict[str, tuple[str, str, list[str]]] = {
    "carfollow/LaneChange-v0": (
        "The paper's first maneuver (Chaibet et al., IEEE CCA 2009, sec. V): the leader changes one "
        "lane to the left over 120 m at constant speed; the follower keeps its 2 m + 2 s gap and "
        "follows it into the next lane.",
        "Both cars in the right lane, 20 m apart, at 16.66 m/s.",
        ["v0: the paper's maneuver, reproduced by `carfollow reproduce` (every bound of the paper passes)."],
    ),
    "carfollow/StopAndGo-v0": (
        "The paper's second maneuver: the leader speeds up, brakes to a stop (22.3-40 s), pulls away "
        "and turns by 0.1 rad; the follower starts in the other lane, faster, and closes in.",
        "Leader in the right lane at 36 km/h; follower in the left lane at 60 km/h, 27.5 m behind.",
        ["v0: the paper's maneuver, reproduced by `carfollow reproduce`."],
    ),
    "carfollow/Random-v0": (
        "A new leader behaviour every reset, drawn from the env's `np_random` within the `random` "
        "section: cruising, speed changes, hard braking to standstill and pull-away, lane changes "
        "both ways, curves. The benchmark's held-out episodes are its seeds 10000-10019.",
        "Drawn within `random`: initial gap 15-50 m, leader speed 8-28 m/s, follower speed within "
        "±4 m/s of it, the lane, lateral and heading jitter.",
        ["v0: initial release; the benchmark suite (version 1) plays its seeds 10000-10019."],
    ),
    "carfollow/Trajectory-v0": (
        'Leaders replayed from a trajectory file, `trajectory={"file": PATH}` (required): highD, '
        "NGSIM, SUMO or highway-env recordings converted by `carfollow import-trajectories` or "
        "`carfollow traffic`, or your own in the trajectory format ([leaders](../../leaders.md)). "
        "Each reset picks a leader-follower pair (or a window of `trajectory.window` s of one).",
        "The recorded follower's gap and speed at the start of the pair (or window), unless "
        "`trajectory.gap` or `trajectory.speed` set them.",
        ["v0: initial release."],
    ),
    "carfollow/Traffic-v0": (
        "`Trajectory-v0` on the traffic shipped with the package: 40 SUMO and 19 highway-env "
        "leader-follower pairs on a three-lane highway, in windows of 60 s.",
        "The recorded follower's gap and speed at the start of the window.",
        ["v0: initial release (the shipped traffic: 40 SUMO and 19 highway-env pairs)."],
    ),
    "carfollow/Platoon-v0": (
        "Mixed autonomy: the agent drives follower 2 of 4 behind a `Random-v0` leader; the other "
        "followers run the reference controller; the reward adds the spacing errors of the cars "
        "behind the agent (`platoon.string_weight` 0.5). The multi-agent form is "
        "`carfollow.platoon_env` (PettingZoo) ([platoons](../../platoons.md)).",
        "As `Random-v0` for the first follower; each further follower starts at its desired gap "
        "behind the one ahead, at the same speed.",
        ["v0: initial release."],
    ),
    "carfollow/CCRs-v0": (
        "Euro NCAP car-to-car rear, stationary target: the follower approaches a stopped car "
        "(`protocol.speed` 10-80 km/h, `protocol.overlap` ±0.5-1) from a time to collision of "
        "`protocol.ttc` (4 s) ([test protocols](../../protocols.md)).",
        "Follower at `protocol.speed` (default 50 km/h), the stopped car ahead at TTC 4 s.",
        ["v0: initial release."],
    ),
    "carfollow/CCRm-v0": (
        "Euro NCAP car-to-car rear, moving target: the follower (30-80 km/h) approaches a car driving at 20 km/h.",
        "Follower at `protocol.speed` (default 50 km/h), the 20 km/h car ahead at TTC 4 s.",
        ["v0: initial release."],
    ),
    "carfollow/CCRb-v0": (
        "Euro NCAP car-to-car rear, braking target: both cars at 50 km/h, `protocol.gap` (12 or "
        "40 m) apart; after `protocol.start` the car in front brakes at `protocol.decel` (2 or 6 m/s²) "
        "to a stop.",
        "Both at 50 km/h, 12 m apart (bumper to bumper) by default.",
        ["v0: initial release."],
    ),
    "carfollow/CutIn-v0": (
        "ACC cut-in (ISO 15622's situation): a slower car from the next lane cuts in between the "
        "follower and the car in front; the follower's target switches to it when it enters the "
        'lane (`info["target_switched"]`).',
        "Follower and the car in front at 100 km/h, at the desired gap; the cut-in car in the next "
        "lane, slower by `protocol.target_speed`, crossing the lane line `protocol.gap` ahead.",
        ["v0: initial release."],
    ),
    "carfollow/CutOut-v0": (
        "ACC cut-out: the car in front leaves the lane and reveals a stopped (or slower) car; the "
        "follower's target switches to the revealed car.",
        "Follower and the car in front at `protocol.speed` (default 50 km/h) at the desired gap; the "
        "revealed car `protocol.gap` ahead of the leaving one.",
        ["v0: initial release."],
    ),
}

#: Ids whose episode cannot run without a file of the user's (their page shows Traffic-v0's).
NEEDS_FILE = {"carfollow/Trajectory-v0": "carfollow/Traffic-v0"}


def _name(env_id: str) -> str:
    return env_id.split("/")[1]


def _slug(env_id: str) -> str:
    return _name(env_id).lower()


def _f(x: float) -> str:
    return f"{x:.4g}"


def render_episode(env_id: str) -> Path:
    """The id's episode under the reference, as the documented command writes it."""
    gif = OUT / "envs" / f"{_slug(env_id)}.gif"
    if not gif.exists():
        # The time series the command also writes is not kept.
        with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
            code = carfollow_main(["simulate", "--env", env_id, "--policy", "smc", "--seed", "0",
                                   "--out", str(Path(tmp) / "episode.csv"), "--gif", str(gif), "--quiet"])  # fmt: skip
        if code != 0:
            raise RuntimeError(f"carfollow simulate --env {env_id} failed ({code})")
    return gif


def env_page(env_id: str) -> str:
    description, start, history = ENV_DOCS[env_id]
    shown = NEEDS_FILE.get(env_id, env_id)
    env = gym.make(shown)
    core: Any = env.unwrapped
    cfg = core.config
    _, info = env.reset(seed=0)
    spec = env.spec
    assert spec is not None
    kwargs = dict(gym.spec(env_id).kwargs)
    steps = spec.max_episode_steps
    dt = 1.0 / cfg["timing"]["control_hz"]
    episode = "the recording (or `trajectory.window`)" if steps is None else f"{steps * dt:g} s ({steps} steps)"
    veh = cfg["vehicle"]
    gif = render_episode(shown)
    lines = [
        f"# {_name(env_id)}",
        "",
        f"```{{image}} {gif.name}",
        f":alt: an episode of {shown} under the reference controller",
        "```",
        "",
        f"*{shown}, seed 0, driven by the paper's reference controller (`carfollow simulate --env {shown} "
        f"--policy smc --out ep.csv --gif ep.gif`).*",
        "",
        "| | |",
        "|---|---|",
        f"| Action Space | `{env.action_space}` |",
        f"| Observation Space | `{env.observation_space}` |",
        f"| Scenario | `{kwargs.get('scenario')}` |",
        f"| Episode | {episode} |",
        f'| Import | `gym.make("{env_id}")` |',
        "",
        "## Description",
        "",
        description,
        "",
        "## Action Space",
        "",
        f"`{env.action_space}`, held for one control period ({dt * 1000:g} ms):",
        "",
        "| Num | Action | Min | Max |",
        "|---|---|---|---|",
        f"| 0 | torque | -1: full braking ({_f(veh['torque_min'])} N m) "
        f"| 1: full drive ({_f(veh['torque_max'])} N m) |",
        f"| 1 | steering | -1: full right (-{_f(veh['steering_max'])} rad) "
        f"| 1: full left ({_f(veh['steering_max'])} rad) |",
        "",
        '0 coasts; torque maps piecewise linearly. `action={"mode": "rate"}` makes the action the '
        'commands\' rate; `residual={"base": "smc"}` adds it to a base controller '
        "([environments](../../environments.md)).",
        "",
        "## Observation Space",
        "",
        f"`{env.observation_space}`: `obs[i] = value / scale`, clipped, never NaN "
        f'(`observation="{cfg["observation"]}"`; the other modes in [environments](../../environments.md)):',
        "",
        "| Num | Name | Unit | Scale | Meaning |",
        "|---|---|---|---|---|",
    ]
    for i, (name, unit, scale, desc) in enumerate(_core.features(cfg)):
        lines.append(f"| {i} | `{name}` | {unit} | {scale:g} | {desc} |")
    r = cfg["reward"]
    terms = [("spacing", "spacing error", "m"), ("lateral", "lateral offset", "m"),
             ("heading", "relative heading", "rad"), ("accel", "acceleration", "m/s²"),
             ("jerk", "jerk", "m/s³"), ("steering_rate", "steering rate", "rad/s")]  # fmt: skip
    lines += [
        "",
        "## Rewards",
        "",
        f"Per control step of `dt` = {dt:g} s: `dt * (alive - sum_i w_i min((x_i / s_i)^2, 1))` with "
        f"alive = {r['alive']:g} and",
        "",
        "| term | weight w | scale s |",
        "|---|---:|---:|",
    ]
    lines += [f"| {label} | {r[k]:g} | {r[k + '_scale']:g} {unit} |" for k, label, unit in terms]
    lines += [
        "",
        f"A collision costs {r['collision_penalty']:g}, any other failure {r['failure_penalty']:g}. "
        'The terms are in `info["reward_terms"]`.',
    ]
    if cfg["platoon"]["string_weight"]:
        lines.append(f"The `string` term weighs the spacing errors of the followers behind the agent by "
                     f"{cfg['platoon']['string_weight']:g}.")  # fmt: skip
    lines += [
        "",
        "## Starting State",
        "",
        start,
        "",
        "At `reset(seed=0)`:",
        "",
        "| gap [m] | leader speed [m/s] | follower speed [m/s] | lateral offset [m] | cars ahead |",
        "|---:|---:|---:|---:|---:|",
        f"| {_f(info['gap'])} | {_f(info['vx_leader'])} | {_f(info['vx_follower'])} | "
        f"{_f(info['lateral_offset'])} | {len(core._core.cars_ahead()) if hasattr(core, '_core') else 1} |",
        "",
        "The observers start at the paper's initial errors (10 m on the gap) and converge in the first seconds.",
        "",
        "## Episode End",
        "",
        'Termination (`info["termination_reason"]`):',
        "",
        f"- `collision`: gap ≤ `termination.collision_gap` ({cfg['termination']['collision_gap']:g} m);",
        f"- `off_road`: the follower beyond the outer lane edges plus `road.shoulder` ({cfg['road']['shoulder']:g} m);",
        f"- `spin_out`: |relative heading| > `termination.max_relative_heading` "
        f"({cfg['termination']['max_relative_heading']:.4g} rad);",
        f"- `lost_leader`: gap > `termination.max_gap` ({cfg['termination']['max_gap']:g} m);",
        "- `non_finite`: a non-finite state.",
        "",
        f"Truncation: the scenario's end, {episode}, also the registered `max_episode_steps`.",
        "",
        "## Arguments",
        "",
        "The call",
        "",
        "```python",
        f"env = gym.make({env_id!r}" + "".join(f", {k}={v!r}" for k, v in kwargs.items()) + ")"
        if env_id not in NEEDS_FILE
        else f'env = gym.make({env_id!r}, trajectory={{"file": "traffic"}})  # or a file of yours',
        "```",
        "",
        "gives the arguments the id is registered with (passing them changes nothing); every section of the "
        "[configuration reference](../configuration.md) is an argument too (`observation`, "
        "`render_mode` and each section's dict of overrides). `carfollow.make` also sets the time "
        "limit of a configured episode.",
        "",
        "## Version History",
        "",
        *[f"- {h}" for h in history],
        "",
    ]
    env.close()
    return "\n".join(lines)


def generate(_app: Any = None, _config: Any = None) -> None:
    (OUT / "envs").mkdir(parents=True, exist_ok=True)
    _write(OUT / "configuration.md", config_reference.markdown())
    missing = set(carfollow.ENV_IDS) ^ set(ENV_DOCS)
    if missing:
        raise RuntimeError(f"env ids without a docs entry (or entries without an id): {sorted(missing)}")
    for env_id in carfollow.ENV_IDS:
        _write(OUT / "envs" / f"{_slug(env_id)}.md", env_page(env_id))


def _write(path: Path, text: str) -> None:
    # Unchanged pages keep their time stamps, so an incremental build rebuilds only what changed.
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def template_docstring(_app: Any, _what: str, _name: str, _obj: Any, _options: Any, lines: list[str]) -> None:
    """The env classes' docstrings are Gymnasium's template in markdown, for ``help()``; here
    each id's generated page says the same, from the env itself."""
    if any(line.strip() == "## Description" for line in lines):
        lines[:] = [
            "The environment of the registered ids; each id's page under :doc:`/environments` documents "
            "its description, spaces, reward, starting state, episode end, arguments and version history "
            "in Gymnasium's template, generated from the env.",
        ]


def setup(app: Any) -> dict[str, Any]:
    app.connect("config-inited", generate)
    app.connect("autodoc-process-docstring", template_docstring)
    return {"parallel_read_safe": True, "version": carfollow.__version__}
