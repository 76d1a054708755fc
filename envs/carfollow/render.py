"""Top-down rendering with matplotlib: the road's lanes (from the scenario's own geometry, as the
core gives it), both cars, their trails and the gap, in a window that follows the pair."""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import Any

import numpy as np

from carfollow import _core

__all__ = ["ROAD_AHEAD", "ROAD_BEHIND", "Renderer"]

# The car's width [m] (its overhangs beyond the axles are the core's).
_WIDTH = 1.8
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
        self._trail_l = ax.plot([], [], color="#4fa3ff", lw=1, alpha=0.7)[0]
        self._trail_f = ax.plot([], [], color="#ffb347", lw=1, alpha=0.7)[0]
        self._gap = ax.plot([], [], color="#ff5050", lw=1.5)[0]
        self._leader = Polygon(np.zeros((4, 2)), closed=True, color="#1f77ff")
        self._follower = Polygon(np.zeros((4, 2)), closed=True, color="#ff8c00")
        ax.add_patch(self._leader)
        ax.add_patch(self._follower)
        self._title = self._fig.text(0.01, 0.93, "", fontsize=9, family="monospace")
        self._pl: deque[tuple[float, float]] = deque(maxlen=_TRAIL)
        self._pf: deque[tuple[float, float]] = deque(maxlen=_TRAIL)

    def draw(self, info: dict[str, Any], road: dict[str, Any]) -> np.ndarray:
        """A frame of the state in ``info`` on ``road`` (the core's ``road_outline``)."""
        xl, yl, psl = info["x_leader"], info["y_leader"], info["heading_leader"]
        xf, yf, psf = info["x_follower"], info["y_follower"], info["heading_follower"]
        if info["t"] == 0.0:
            for trail in (self._pl, self._pf):
                trail.clear()
        self._pl.append((xl, yl))
        self._pf.append((xf, yf))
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
        self._trail_l.set_data(*np.array(self._pl).T)
        self._trail_f.set_data(*np.array(self._pf).T)
        self._leader.set_xy(_car(xl, yl, psl, self._lf, self._lr))
        self._follower.set_xy(_car(xf, yf, psf, self._lf, self._lr))
        q = (xl - self._lr * math.cos(psl), yl - self._lr * math.sin(psl))
        s = (xf + self._lf * math.cos(psf), yf + self._lf * math.sin(psf))
        self._gap.set_data([s[0], q[0]], [s[1], q[1]])
        # Follow the pair: both cars in view, whatever the gap.
        mx, my = (xl + xf) / 2, (yl + yf) / 2
        half = max(_VIEW_MIN, abs(xl - xf) + 2 * _VIEW_MARGIN, (abs(yl - yf) + 2 * _VIEW_MARGIN) / _ASPECT) / 2
        self._ax.set_xlim(mx - half, mx + half)
        self._ax.set_ylim(my - _ASPECT * half, my + _ASPECT * half)
        self._title.set_text(
            f"t {info['t']:6.2f} s   gap {info['gap']:6.2f} m   spacing error {info['spacing_error']:+6.2f} m   "
            f"v {info['vx_follower']:5.2f}/{info['vx_leader']:5.2f} m/s   dyr {info['lateral_offset']:+5.2f} m"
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
