"""Top-down rendering with matplotlib: the road's lanes (from the scenario's own geometry, as the
core gives it), both cars, their trails and the gap, in a window that follows the pair."""

from __future__ import annotations

import logging
import math
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from carfollow import _core

__all__ = ["ROAD_AHEAD", "ROAD_BEHIND", "Renderer", "write_gif"]

# The car's width [m] and its overhangs beyond the axles are the core's.
_WIDTH = _core.WIDTH
# The view: at least 80 m along the road, both cars and 20 m around them; the axes' aspect.
_VIEW_MIN, _VIEW_MARGIN, _ASPECT = 80.0, 20.0, 0.32
_TRAIL = 400
#: The road asked of the core around the leader [m]: the view reaches behind the follower, and
#: the gap may be wide.
ROAD_BEHIND, ROAD_AHEAD = 350.0, 100.0


def _car(x: float, y: float, psi: float, lf: float, lr: float) -> np.ndarray:
    """Corners of a car's body (CG at ``(x, y)``, heading ``psi``)."""
    front, rear, half = lf + _core.FRONT_OVERHANG, lr + _core.REAR_OVERHANG, _WIDTH / 2
    local = np.array([[front, half], [-rear, half], [-rear, -half], [front, -half]])
    c, s = math.cos(psi), math.sin(psi)
    corners: np.ndarray = local @ np.array([[c, s], [-s, c]]) + np.array([x, y])
    return corners


class Renderer:
    """Draws frames from an env's ``info`` dict; ``human=True`` shows them in a window."""

    def __init__(self, config: dict[str, Any], human: bool) -> None:
        import matplotlib

        self._human = human
        if human:
            import matplotlib.pyplot as plt

            if matplotlib.get_backend().lower() in {"agg", "pdf", "ps", "svg", "cairo", "template"}:
                logging.getLogger("carfollow").warning(
                    "render_mode='human' needs a display; matplotlib's backend is %r: frames are drawn, not shown",
                    matplotlib.get_backend(),
                )
            plt.ion()
            self._fig = plt.figure(figsize=(9, 3.2))
        else:
            from matplotlib.figure import Figure

            self._fig = Figure(figsize=(9, 3.2), dpi=80)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.patches import Polygon

        if not human:
            FigureCanvasAgg(self._fig)
        veh = config["vehicle"]
        self._lf, self._lr = veh["lf"], veh["lr"]
        ax = self._ax = self._fig.add_axes((0.0, 0.0, 1.0, 0.9))
        ax.set_aspect("equal")
        ax.set_facecolor("#5a5a5a")
        ax.set_xticks([])
        ax.set_yticks([])
        self._edges: list[Any] = []
        self._title = self._fig.text(0.01, 0.93, "", fontsize=9, family="monospace")
        self._polygon = Polygon
        self._cars: list[Any] = []  # leader first, then the followers
        self._trails: list[Any] = []
        self._gaps: list[Any] = []
        self._history: list[deque[tuple[float, float]]] = []
        self._others: list[Any] = []  # the scenario's other cars ahead (not tracked now)
        self._target = 0

    def _grow(self, n: int) -> None:
        """Artists for a leader and ``n`` followers (the first follower orange, the rest lighter)."""
        while len(self._cars) < n + 1:
            k = len(self._cars)
            colour = "#1f77ff" if k == 0 else ("#ff8c00" if k == 1 else "#ffc266")
            car = self._polygon(np.zeros((4, 2)), closed=True, color=colour)
            self._ax.add_patch(car)
            self._cars.append(car)
            self._trails.append(self._ax.plot([], [], color="#4fa3ff" if k == 0 else "#ffb347", lw=1, alpha=0.7)[0])
            self._history.append(deque(maxlen=_TRAIL))
            if k > 0:
                self._gaps.append(self._ax.plot([], [], color="#ff5050", lw=1.5)[0])

    def draw(
        self,
        info: dict[str, Any] | list[dict[str, Any]],
        road: dict[str, Any],
        primary: int = 0,
        cars_ahead: list[tuple[float, float, float]] | None = None,
    ) -> np.ndarray:
        """A frame of the state in ``info`` (the diagnostics of each follower, front to back, or
        of the pair's one) on ``road`` (the core's ``road_outline``); the title shows follower
        ``primary``'s. ``cars_ahead`` (the core's): every car ahead, the tracked one
        (``info["target"]``) drawn as the leader, the others grey."""
        rows = info if isinstance(info, list) else [info]
        self._grow(len(rows))
        target = int(rows[0].get("target", 0))
        if target != self._target:
            self._history[0].clear()  # a new car tracked: its trail starts here
        self._target = target
        others = [c for k, c in enumerate(cars_ahead or []) if k != target]
        while len(self._others) < len(others):
            car = self._polygon(np.zeros((4, 2)), closed=True, color="#b0b0b0")
            self._ax.add_patch(car)
            self._others.append(car)
        for k, artist in enumerate(self._others):
            artist.set_xy(_car(*others[k], self._lf, self._lr) if k < len(others) else np.zeros((4, 2)))
        poses = [(rows[0]["x_leader"], rows[0]["y_leader"], rows[0]["heading_leader"])]
        poses += [(r["x_follower"], r["y_follower"], r["heading_follower"]) for r in rows]
        if rows[0]["t"] == 0.0:
            for trail in self._history:
                trail.clear()
        # The lane lines: offsets from the road's reference line, whatever was drawn before.
        c = np.asarray(road["centre"], dtype=np.float64).reshape(-1, 3)
        lines = road["lines"]
        while len(self._edges) < len(lines):
            self._edges.append(self._ax.plot([], [], color="w", lw=1.5)[0])
        for line, (d, solid) in zip(self._edges, lines, strict=False):
            line.set_data(c[:, 0] - d * np.sin(c[:, 2]), c[:, 1] + d * np.cos(c[:, 2]))
            line.set_linestyle("-" if solid else "--")
        for line in self._edges[len(lines) :]:
            line.set_data([], [])
        for k, (x, y, psi) in enumerate(poses):
            self._history[k].append((x, y))
            self._trails[k].set_data(*np.array(self._history[k]).T)
            self._cars[k].set_xy(_car(x, y, psi, self._lf, self._lr))
            if k > 0:
                (xp, yp, pp) = poses[k - 1]
                q = (xp - self._lr * math.cos(pp), yp - self._lr * math.sin(pp))
                s = (x + self._lf * math.cos(psi), y + self._lf * math.sin(psi))
                self._gaps[k - 1].set_data([s[0], q[0]], [s[1], q[1]])
        for k in range(len(poses), len(self._cars)):
            self._cars[k].set_xy(np.zeros((4, 2)))
            self._trails[k].set_data([], [])
            self._gaps[k - 1].set_data([], [])
        # Follow the string: every car in view, whatever the gaps (other cars ahead: if near).
        near = [c for c in others if abs(c[0] - poses[-1][0]) < 150.0]
        xs, ys = np.array([p[0] for p in poses + near]), np.array([p[1] for p in poses + near])
        mx, my = (xs.max() + xs.min()) / 2, (ys.max() + ys.min()) / 2
        span = max(_VIEW_MIN, np.ptp(xs) + 2 * _VIEW_MARGIN, (np.ptp(ys) + 2 * _VIEW_MARGIN) / _ASPECT)
        half = span / 2
        self._ax.set_xlim(mx - half, mx + half)
        self._ax.set_ylim(my - _ASPECT * half, my + _ASPECT * half)
        r = rows[primary]
        who = f"follower {primary + 1}/{len(rows)}   " if len(rows) > 1 else ""
        self._title.set_text(
            f"t {r['t']:6.2f} s   {who}gap {r['gap']:6.2f} m   spacing error {r['spacing_error']:+6.2f} m   "
            f"v {r['vx_follower']:5.2f}/{r['vx_leader']:5.2f} m/s   dyr {r['lateral_offset']:+5.2f} m"
        )
        canvas = self._fig.canvas
        canvas.draw()
        frame: np.ndarray = np.asarray(canvas.buffer_rgba())[..., :3].copy()  # type: ignore[attr-defined]
        if self._human:
            canvas.flush_events()
        return frame

    def close(self) -> None:
        if self._human:
            import matplotlib.pyplot as plt

            plt.close(self._fig)


def write_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """Writes ``rgb_array`` frames as an animated GIF that plays at ``fps`` (looping)."""
    from PIL import Image

    if not frames:
        raise ValueError("write_gif: no frames")
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0, optimize=True)
