"""The paper's Fig. 3-5 from reproduced episodes (matplotlib, written as PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from carfollow.policies import TRACE_FIELDS

if TYPE_CHECKING:
    from carfollow.episode import Episode

__all__ = ["paper_figures"]


def _est_vs_true(ax: Any, ep: Episode, est: str, true: str, label: str) -> None:
    t = ep.column("t")
    ax.plot(t, ep.column(true), color="k", lw=1.2, label="true")
    ax.plot(t, ep.column(est), color="tab:red", lw=0.9, ls="--", label="estimated")
    ax.set(xlabel="time (s)", ylabel=label)
    ax.legend(loc="best", fontsize=8)


def _series(ax: Any, t: np.ndarray, y: np.ndarray, ylabel: str, title: str, bounds: tuple[float, float] | None) -> None:
    """One time series of the follower, with the paper's bounds dotted (or the zero line)."""
    ax.plot(t, y, color="tab:orange")
    for v in bounds or (0.0,):
        ax.axhline(v, color="tab:gray" if bounds else "k", ls=":" if bounds else "-", lw=1 if bounds else 0.6)
    ax.set(xlabel="time (s)", ylabel=ylabel, title=title)


def paper_figures(episodes: dict[str, Episode], out: Path) -> list[Path]:
    """Writes ``fig3_lane_change_observers.png``, ``fig4_lane_change_control.png`` and
    ``fig5_stop_and_go.png`` (the layout of the paper's figures) into ``out``."""
    from matplotlib.figure import Figure

    written = []
    lc, sg = episodes["lane_change"], episodes["stop_and_go"]

    # Fig. 3: sliding manifold and observers, lane change.
    fig = Figure(figsize=(12, 10), layout="constrained")
    axes = fig.subplots(3, 2).ravel()
    trace = np.asarray(lc.traces)
    s_lat, z_lat = trace[:, TRACE_FIELDS.index("s_lat")], trace[:, TRACE_FIELDS.index("z_lat")]
    t = lc.column("t")
    # The twisting law drives the commanded S_lat' (its state); S_lat itself carries the
    # observers' chattering, so its numerical derivative would be noise.
    axes[0].plot(z_lat, s_lat, color="tab:blue", lw=0.8)
    axes[0].plot(z_lat[-1], s_lat[-1], "o", color="tab:red", label="end")
    axes[0].legend(fontsize=8)
    axes[0].set(xlabel="commanded derivative of S_lat (m/s^2)", ylabel="S_lat (m/s)", title="(a) sliding manifold")
    _est_vs_true(axes[1], lc, "psi_r_dot_est", "psi_r_dot_true", "relative yaw rate (rad/s)")
    axes[1].set_title("(b) variation of relative yaw angle")
    _est_vs_true(axes[2], lc, "yaw_rate_leader_est", "yaw_rate_leader_true", "leader yaw rate (rad/s)")
    axes[2].set_title("(c) yaw rate of the leader")
    _est_vs_true(axes[3], lc, "dxr_dot_est", "dxr_dot_true", "dxr' (m/s)")
    axes[3].set_title("(d) variation of longitudinal distance")
    _est_vs_true(axes[4], lc, "dyr_dot_est", "dyr_dot_true", "dyr' (m/s)")
    axes[4].set_title("(e) variation of lateral displacement")
    axes[5].set_axis_off()
    fig.suptitle("Fig. 3 - lane change: sliding manifold and observers")
    written.append(out / "fig3_lane_change_observers.png")
    fig.savefig(written[-1], dpi=110)

    # Fig. 4: lane change control.
    fig = Figure(figsize=(12, 8), layout="constrained")
    a = fig.subplots(2, 2).ravel()
    a[0].plot(lc.column("x_leader"), lc.column("y_leader"), ls="-.", color="tab:blue", label="leader")
    a[0].plot(lc.column("x_follower"), lc.column("y_follower"), color="tab:orange", label="follower")
    a[0].set(xlabel="longitudinal position (m)", ylabel="lateral position (m)", title="(a) paths")
    a[0].legend(fontsize=8)
    _series(a[1], t, np.degrees(lc.column("steering")), "steering angle (deg)", "(b) steering angle", (-1.2, 0.8))
    _series(a[2], t, lc.column("accel"), "acceleration (m/s^2)", "(c) longitudinal acceleration", (-1.5, 1.5))
    _series(a[3], t, lc.column("spacing_error"), "spacing error (m)", "(d) spacing error", None)
    fig.suptitle("Fig. 4 - lane change: paths and control (dotted: the paper's bounds)")
    written.append(out / "fig4_lane_change_control.png")
    fig.savefig(written[-1], dpi=110)

    # Fig. 5: stop and go.
    fig = Figure(figsize=(12, 11), layout="constrained")
    b = fig.subplots(3, 2).ravel()
    ts = sg.column("t")
    b[0].plot(ts, sg.column("vx_leader") * 3.6, ls="-.", color="tab:blue", label="leader")
    b[0].plot(ts, sg.column("vx_follower") * 3.6, color="tab:orange", label="follower")
    b[0].set(xlabel="time (s)", ylabel="speed (km/h)", title="(a) longitudinal speeds")
    b[0].legend(fontsize=8)
    _series(b[1], ts, sg.column("torque"), "composite torque (N m)", "(b) composite torque", (-1500, 1500))
    _series(b[2], ts, sg.column("spacing_error"), "spacing error (m)", "(c) spacing error", (-10, 2))
    accel_bounds = (-0.3 * 9.81, 0.2 * 9.81)
    _series(b[3], ts, sg.column("accel"), "acceleration (m/s^2)", "(d) longitudinal acceleration", accel_bounds)
    _est_vs_true(b[4], sg, "dyr_dot_est", "dyr_dot_true", "dyr' (m/s)")
    b[4].set_title("(e) variation of lateral displacement")
    _est_vs_true(b[5], sg, "dxr_dot_est", "dxr_dot_true", "dxr' (m/s)")
    b[5].set_title("(f) variation of longitudinal distance")
    fig.suptitle("Fig. 5 - stop and go (dotted: the paper's bounds)")
    written.append(out / "fig5_stop_and_go.png")
    fig.savefig(written[-1], dpi=110)
    return written
