"""Recorded leaders through the public API: the trajectory format and its errors (file, row,
column), the importers on small files in each dataset's exact layout and quirks, the
trajectory envs (checkers, vector parity, snapshots, rendering from the scenario's geometry),
the shipped traffic, and both traffic generators end to end."""

from __future__ import annotations

import csv
import math
import pickle
import subprocess
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import carfollow
from carfollow.evaluation import rollouts
from carfollow.metrics import summarize
from carfollow.trajectories import highd, ngsim, read, sumo, write


def _pair(n: int = 300, dt: float = 0.1, gap: float = 35.0, lanes: bool = True) -> dict:
    t = np.arange(n) * dt
    x = 50.0 + 18.0 * t + 2.0 * np.sin(0.3 * t)
    y = np.where(t > 12.0, np.minimum((t - 12.0) / 5.0, 1.0), 0.0)
    y = 3.5 * (0.5 - 0.5 * np.cos(np.pi * y))  # one smooth lane change to the left
    tr = {
        "id": "pair",
        "t": t.tolist(),
        "x": x.tolist(),
        "y": y.tolist(),
        "length": 4.6,
        "follower": {"x": (50.0 - gap + 18.0 * t).tolist(), "y": np.zeros(n).tolist(), "length": 4.6},
    }
    if lanes:
        tr["lanes"] = {"count": 2, "width": 3.5, "right_edge": -1.75}
    return tr


@pytest.fixture
def pair_csv(tmp_path: Path) -> Path:
    return write([_pair(), {**_pair(400), "id": "second"}], tmp_path / "pairs.csv")


def test_the_format_round_trips_through_csv_and_npz(tmp_path: Path) -> None:
    tracks = [_pair(), {**_pair(120, lanes=True), "id": "b"}]
    with pytest.raises(carfollow.ConfigError, match="columns \\['speed'\\] are given for some trajectories only"):
        write([tracks[0], {**tracks[1], "speed": [18.0] * 120}], tmp_path / "ragged.csv")
    tracks = [{**tr, "speed": [18.0] * len(tr["t"])} for tr in tracks]
    for suffix in (".csv", ".npz"):
        path = write(tracks, tmp_path / f"t{suffix}")
        back = read(path)
        assert [b["id"] for b in back] == ["pair", "b"]
        assert np.allclose(back[0]["x"], tracks[0]["x"]) and back[0]["lanes"] == tracks[0]["lanes"]
        assert back[1]["speed"] == [18.0] * 120 and back[0]["follower"]["length"] == 4.6
    rows = list(csv.reader((tmp_path / "t.csv").open()))
    assert rows[0][:4] == ["id", "t", "x", "y"] and len(rows) == 1 + 300 + 120


def _csv(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def _rows(n: int, f=lambda k: (0.1 * k, 20.0 * 0.1 * k, 0.0)) -> list[str]:  # type: ignore[no-untyped-def]
    return [",".join(str(v) for v in f(k)) for k in range(n)]


@pytest.mark.parametrize(
    ("header", "rows", "message"),
    [
        ("t,x", _rows(10, lambda k: (0.1 * k, 2.0 * k)), "missing columns ['y']"),
        ("t,x,y,wheels", _rows(10, lambda k: (0.1 * k, 2.0 * k, 0, 4)), "unknown columns ['wheels']"),
        ("t,x,y", [], "holds no rows"),
        ("t,x,y", [*_rows(5), "0.5,abc,0"], "row 7, column x: 'abc' is not a number"),
        ("t,x,y", [*_rows(5), "0.4,10,0", *_rows(10, lambda k: (0.5 + 0.1 * k, 12 + 2.0 * k, 0))],
         'trajectory "0", row 7, column t: time 0.4 does not increase'),
        ("t,x,y", [*_rows(8), "0.8,16,nan"], "row 10, column y: NaN is not a number"),
        ("t,x,y", [*_rows(8), *_rows(8, lambda k: (3.0 + 0.1 * k, 60 + 2.0 * k, 0))],
         "row 10, column t: 2.300 s since the last sample: the sample rate must be at least 1 Hz"),
        ("t,x,y", _rows(20, lambda k: (0.1 * k, 20.0 * 0.1 * k / 0.3048 * 2, 0)), "more than any car drives"),
        ("t,x,y,lanes,lane_width", _rows(10, lambda k: (0.1 * k, 2.0 * k, 0, 2, 3.5)), "lane geometry needs all of"),
    ],
)  # fmt: skip
def test_bad_files_name_the_file_the_row_and_the_column(tmp_path: Path, header: str, rows: list, message: str) -> None:
    path = _csv(tmp_path / "bad.csv", header, rows)
    with pytest.raises(carfollow.ConfigError) as err:
        carfollow.trajectories.load(str(path))
    assert message in str(err.value) and str(path) in str(err.value), str(err.value)


def test_npz_files_that_are_not_trajectory_files_name_the_file_and_what_is_wrong(tmp_path: Path) -> None:
    cases = {
        "bytes.npz": "is not an .npz archive",
        "objects.npz": "column t cannot be read without unpickling Python objects",
        "columns.npz": "column t has shape (4, 2); every column is one-dimensional",
        "strings.npz": "column x holds values of dtype <U1, not numbers",
    }
    (tmp_path / "bytes.npz").write_bytes(np.random.default_rng(0).bytes(300))
    np.savez(tmp_path / "objects.npz", t=np.array([0.0, 1.0], dtype=object), x=np.zeros(2), y=np.zeros(2))
    np.savez(tmp_path / "columns.npz", t=np.zeros((4, 2)), x=np.zeros((4, 2)), y=np.zeros((4, 2)))
    np.savez(tmp_path / "strings.npz", t=np.zeros(2), x=np.array(["a", "b"]), y=np.zeros(2))
    for name, message in cases.items():
        path = tmp_path / name
        with pytest.raises(carfollow.ConfigError) as err:
            gym.make("carfollow/Trajectory-v0", trajectory={"file": str(path)})
        assert str(path) in str(err.value) and message in str(err.value), str(err.value)


def test_a_leader_driving_towards_minus_x_is_refused(tmp_path: Path) -> None:
    # The other carriageway of a highway, not turned around: the format's x runs along the road.
    path = _csv(tmp_path / "backwards.csv", "t,x,y", _rows(50, lambda k: (0.1 * k, -2.0 * k, 0.0)))
    with pytest.raises(carfollow.ConfigError, match=r"row 2, column x, y: the car drives towards -x"):
        gym.make("carfollow/Trajectory-v0", trajectory={"file": str(path)})


def test_episodes_longer_than_a_trajectory_and_missing_files_are_refused(pair_csv: Path) -> None:
    with pytest.raises(
        carfollow.ConfigError, match='trajectory "pair", column t: lasts 29.90 s, shorter than the episode'
    ):
        gym.make("carfollow/Trajectory-v0", trajectory={"file": str(pair_csv), "window": 35})
    with pytest.raises(carfollow.ConfigError, match="needs trajectory=\\{'file': PATH\\}"):
        gym.make("carfollow/Trajectory-v0")
    with pytest.raises(carfollow.ConfigError, match="no trajectory file at nowhere.csv"):
        gym.make("carfollow/Trajectory-v0", trajectory={"file": "nowhere.csv"})
    with pytest.raises(carfollow.ConfigError, match="only by the trajectory scenario"):
        gym.make("carfollow/Random-v0", trajectory={"file": str(pair_csv)})
    with pytest.raises(carfollow.ConfigError, match="trajectory.window = 0.5 is out of range"):
        gym.make("carfollow/Trajectory-v0", trajectory={"file": str(pair_csv), "window": 0.5})


@pytest.mark.parametrize("observation", ["estimated", "measured", "full"])
def test_trajectory_envs_pass_the_checker_in_every_mode(pair_csv: Path, observation: str) -> None:
    env = gym.make("carfollow/Trajectory-v0", trajectory={"file": str(pair_csv), "window": 20}, observation=observation)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs) and info["t"] == 0.0


def test_the_reference_follows_a_recorded_lane_change(pair_csv: Path) -> None:
    env = carfollow.make("carfollow/Trajectory-v0", trajectory={"file": str(pair_csv), "gap": 25.0})
    policy = carfollow.SlidingModePolicy(env)
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        assert info["gap"] == pytest.approx(25.0)
        while True:
            obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
            if terminated or truncated:
                break
        assert not terminated, info["termination_reason"]
        assert abs(info["lateral_offset"]) < 0.3 and info["road_lateral"] == pytest.approx(3.5, abs=0.3)


def test_vector_env_snapshots_and_pickles_replay_the_same_numbers(pair_csv: Path) -> None:
    kw = {"trajectory": {"file": str(pair_csv), "window": 15}, "sensors": {"lidar": {"noise_std": 0.05}}}
    vec = carfollow.CarFollowVectorEnv(num_envs=3, scenario="trajectory", **kw)
    obs, _ = vec.reset(seed=5)
    acts = np.random.default_rng(0).uniform(-0.2, 0.4, (200, 3, 2))
    got = [obs]
    for a in acts:
        got.append(vec.step(a)[0])
    for i in range(3):
        env = gym.make("carfollow/Trajectory-v0", **kw)
        o, _ = env.reset(seed=5 + i)
        assert np.array_equal(o, got[0][i])
        for t in range(150):
            o, _, term, trunc, _ = env.step(acts[t, i])
            assert np.array_equal(o, got[t + 1][i]), (i, t)
    env = gym.make("carfollow/Trajectory-v0", **kw).unwrapped
    env.reset(seed=2)
    for _ in range(50):
        env.step([0.1, 0.0])
    snap = env.get_state()
    a = [env.step([0.2, 0.0])[0] for _ in range(30)]
    env.reset(seed=9)
    env.set_state(snap)
    assert all(np.array_equal(x, env.step([0.2, 0.0])[0]) for x in a)
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.step([0.0, 0.0])[0], env.step([0.0, 0.0])[0])


def _white_columns(frame: np.ndarray) -> np.ndarray:
    """Columns of a frame that hold lane-line pixels (white, antialiased: light grey), below the
    title."""
    return np.flatnonzero((frame[30:] > 180).all(axis=2).any(axis=0))


@pytest.mark.parametrize(("env_id", "times"), [("carfollow/LaneChange-v0", [0.0, 3.0, 15.0]),
                                               ("carfollow/Random-v0", [20.0])])  # fmt: skip
def test_a_frame_rendered_on_its_own_shows_the_road_across_the_view(env_id: str, times: list[float]) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    policy = carfollow.SlidingModePolicy(env)
    for t in times:
        while info["t"] < t - 1e-9:
            obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
            assert not (terminated or truncated)
        frame = env.render()
        cols = _white_columns(frame)
        # Lane lines from the left edge of the view (behind the follower) to its right edge.
        assert cols.min() < 0.05 * frame.shape[1] and cols.max() > 0.95 * frame.shape[1], (t, cols.min(), cols.max())
        road = env.unwrapped._core.road_outline(350.0, 100.0)
        assert len(road["lines"]) == 3
        (right, _), (left, _) = road["lines"][0], road["lines"][-1]
        assert right - 1.5 < info["road_lateral"] < left + 1.5, "the follower is on the road drawn"


def test_the_shipped_traffic_is_followed_without_failure() -> None:
    env = carfollow.make("carfollow/Traffic-v0", trajectory={"file": "traffic-sumo"})
    assert env.spec.max_episode_steps == 6000
    sections = {"trajectory": env.spec.kwargs["trajectory"]}
    episodes = rollouts("smc", ["trajectory"] * 8, list(range(10_000, 10_008)), sections)
    s = summarize(episodes)
    assert s["collisions"] == 0 and s["failures"] == 0, s["failures_by_reason"]
    recorded = summarize(rollouts("recorded", ["trajectory"] * 8, list(range(10_000, 10_008)), sections))
    assert recorded["episodes"] == 8 and recorded["jerk_rms"] < 10.0 and math.isnan(recorded["observer_rms"])
    ids = carfollow.trajectories.load("traffic").ids
    assert {i.split("/")[0] for i in ids} == {"traffic_sumo", "traffic_highway_env"}
    with pytest.raises(carfollow.ConfigError, match="replays the follower recorded"):
        rollouts("recorded", ["random"], [0])


def highd_recording(tmp: Path) -> Path:
    """A tiny highD recording: vehicle 2 follows vehicle 1 towards -x (direction 1, upper half),
    vehicle 4 follows 3 towards +x (direction 2) for too short a time, 5 drives alone."""
    (tmp / "01_recordingMeta.csv").write_text(
        "id,frameRate,speedLimit,upperLaneMarkings,lowerLaneMarkings\n1,25,-1,8.5;12.25;16.0,21.0;24.75;28.5\n"
    )
    (tmp / "01_tracksMeta.csv").write_text(
        "id,width,height,initialFrame,finalFrame,numFrames,class,drivingDirection\n"
        "1,4.5,1.9,0,499,500,Car,1\n2,4.2,1.8,0,499,500,Car,1\n3,12.0,2.5,0,99,100,Truck,2\n"
        "4,4.4,1.8,0,99,100,Car,2\n5,4.0,1.8,0,499,500,Car,2\n"
    )
    header = ("frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,frontSightDistance,"
              "backSightDistance,dhw,thw,ttc,precedingXVelocity,precedingId,followingId,leftPrecedingId,"
              "leftAlongsideId,leftFollowingId,rightPrecedingId,rightAlongsideId,rightFollowingId,laneId")  # fmt: skip
    rows = []
    for f in range(500):
        t = f / 25
        rows.append(f"{f},1,{350 - 30 * t},{9.4},4.5,1.9,-30,0,0,0,0,0,0,0,0,0,0,2,0,0,0,0,0,0,2")
        rows.append(f"{f},2,{390 - 30 * t},{9.5},4.2,1.8,-30,0,0,0,0,0,40,1.3,0,-30,1,0,0,0,0,0,0,0,2")
        if f < 100:
            rows.append(f"{f},3,{20 + 25 * t},{22.0},12.0,2.5,25,0,0,0,0,0,0,0,0,0,0,4,0,0,0,0,0,0,5")
            rows.append(f"{f},4,{-10 + 25 * t},{22.1},4.4,1.8,25,0,0,0,0,0,30,1.2,0,25,3,0,0,0,0,0,0,0,5")
        rows.append(f"{f},5,{5 + 27 * t},{26.0},4.0,1.8,27,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,6")
    return _csv(tmp / "01_tracks.csv", header, rows)


def test_highd_importer_handles_its_frame_and_directions(tmp_path: Path) -> None:
    tracks, report = highd.import_highd(highd_recording(tmp_path), min_duration=10.0)
    assert (report.vehicles, report.pairs, report.kept) == (5, 2, 1), str(report)
    assert report.dropped == {"following for less than 10 s": 1}
    (tr,) = tracks
    # Direction 1 drives towards -x in the image: towards +x in the format, y flipped back.
    assert np.all(np.diff(tr["x"]) > 0) and tr["x"][0] == pytest.approx(-(350 + 2.25))
    assert tr["y"][0] == pytest.approx(9.4 + 0.95)  # image y + height / 2 (direction 1 keeps y)
    assert tr["lanes"] == {"count": 2, "width": pytest.approx(3.75), "right_edge": 8.5}
    assert tr["length"] == 4.5 and tr["follower"]["length"] == 4.2
    assert tr["heading"][0] == pytest.approx(0.0) and tr["speed"][0] == pytest.approx(30.0)
    env = gym.make("carfollow/Trajectory-v0", trajectory={"file": str(write(tracks, tmp_path / "h.csv"))})
    _, info = env.reset(seed=0)
    assert 8.5 < info["y_leader"] < 16.0


def _ngsim(tmp: Path) -> Path:
    """NGSIM in feet: vehicle 7 follows 3 (reused: id 3 leaves and a new 3 appears later)."""
    header = ("Vehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,Global_Y,v_length,v_Width,"
              "v_Class,v_Vel,v_Acc,Lane_ID,Preceding,Following,Space_Headway,Time_Headway")  # fmt: skip
    rows = []
    for f in range(100, 300):
        t = f / 10
        rows.append(f"3,{f},200,{f * 100},12.0,{100 + 60 * t},0,0,15.0,6,2,60,0,2,0,7,0,0")
        rows.append(f"7,{f},200,{f * 100},12.3,{40 + 60 * t},0,0,14.0,6,2,60,0,2,3,0,60,1.0")
    for f in range(400, 450):  # a different vehicle with the same id, after a gap
        rows.append(f"3,{f},50,{f * 100},24.0,{900 + 50 * f / 10},0,0,16.0,6,2,50,0,3,0,0,0,0")
    return _csv(tmp / "trajectories-0750am-0805am.csv", header, rows)


def test_ngsim_importer_converts_feet_and_splits_reused_ids(tmp_path: Path) -> None:
    tracks, report = ngsim.import_ngsim(_ngsim(tmp_path), min_duration=10.0)
    assert report.vehicles == 3 and report.kept == 1, str(report)
    assert "reused vehicle ids split" in str(report)
    (tr,) = tracks
    assert tr["t"][0] == pytest.approx(10.0) and len(tr["t"]) == 200
    assert tr["x"][0] == pytest.approx((100 + 60 * 10) * 0.3048 - 7.5 * 0.3048)  # front centre to centre
    assert tr["y"][0] == pytest.approx(-12.0 * 0.3048) and "lanes" not in tr
    # Video noise wants smoothing; with it the pair is a leader to follow.
    path = write(tracks, tmp_path / "ngsim.npz")
    env = gym.make("carfollow/Trajectory-v0", trajectory={"file": str(path), "smoothing": 0.5})
    env.reset(seed=0)


def _fcd(tmp: Path) -> Path:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<fcd-export>"]
    for k in range(150):
        t = 0.1 * k
        lines.append(f'  <timestep time="{t:.2f}">')
        lines.append(f'    <vehicle id="lead" x="{60 + 20 * t:.6f}" y="-4.80" angle="90.00" type="car" speed="20.00" '
                     f'pos="{60 + 20 * t:.6f}" lane="A0B0_1" slope="0.00"/>')  # fmt: skip
        lines.append(f'    <vehicle id="follow" x="{20 + 20 * t:.6f}" y="-4.80" angle="90.00" type="car" '
                     f'speed="20.00" pos="{20 + 20 * t:.6f}" lane="A0B0_1" slope="0.00"/>')  # fmt: skip
        lines.append(f'    <vehicle id="alone" x="{10 + 25 * t:.6f}" y="-1.60" angle="90.00" type="car" '
                     f'speed="25.00" pos="{10 + 25 * t:.6f}" lane="A0B0_2" slope="0.00"/>')  # fmt: skip
        lines.append("  </timestep>")
    lines.append("</fcd-export>")
    path = tmp / "fcd.xml"
    path.write_text("\n".join(lines))
    return path


def test_sumo_fcd_importer_finds_leaders_by_lane_and_centres_the_front_bumper(tmp_path: Path) -> None:
    tracks, report = sumo.import_sumo_fcd(_fcd(tmp_path), min_duration=10.0, lengths={"car": 4.6})
    assert (report.vehicles, report.kept) == (3, 1), str(report)
    (tr,) = tracks
    assert tr["id"].startswith("sumo/fcd/follow<lead")
    assert tr["x"][0] == pytest.approx(60 - 2.3) and tr["heading"][0] == pytest.approx(0.0)  # angle 90: +x
    assert tr["follower"]["x"][0] == pytest.approx(20 - 2.3)


@pytest.mark.parametrize("source", ["sumo", "highway-env"])
def test_traffic_generators_run_end_to_end(tmp_path: Path, source: str) -> None:
    out = tmp_path / f"{source}.npz"
    cmd = ["carfollow", "traffic", "--source", source, "--duration", "90", "--min-duration", "30",
           "--max-pairs", "6", "--seed", "3", "--out", str(out)]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "kept" in r.stdout and out.exists()
    tracks = read(out)
    assert 1 <= len(tracks) <= 6 and all("follower" in t and "lanes" in t for t in tracks)
    env = carfollow.make("carfollow/Trajectory-v0", trajectory={"file": str(out), "window": 30})
    policy = carfollow.SlidingModePolicy(env)
    obs, _ = env.reset(seed=0)
    while True:
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        if terminated or truncated:
            break
    assert not terminated, info["termination_reason"]


def test_import_command_reports_and_writes(tmp_path: Path) -> None:
    cmd = ["carfollow", "import-trajectories", "--format", "sumo-fcd", str(_fcd(tmp_path)), "--out"]
    r = subprocess.run([*cmd, str(tmp_path / "out.csv"), "--min-duration", "10"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "3 vehicles, 1 leader-follower pairs, 1 kept" in r.stdout and (tmp_path / "out.csv").exists()
    r = subprocess.run([*cmd, str(tmp_path / "none.csv"), "--min-duration", "100"], capture_output=True, text=True)
    assert r.returncode == 2 and "nothing to write" in r.stderr
