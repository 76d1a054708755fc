"""String stability of a platoon driven by one of the core's controllers (``carfollow platoon``).

Two measurements, as in the literature (Ploeg, van de Wouw and Nijmeijer, IEEE TCST 2014):

* a time-domain test: the leader runs an excitation (a brake, a sine, the paper's stop-and-go,
  a random drive) and the norms of successive followers' spacing errors
  ``e_i = d_i - (r + h v_i)`` and accelerations are compared: strictly string stable in L2
  (Linf) when ``||e_i|| <= ||e_{i-1}||`` for every follower after the first, and likewise
  for accelerations from the leader's on;
* a frequency sweep: the leader's speed is a sine at each of ``SWEEP_HZ``, and the steady-state
  amplitude ratio of successive followers' speeds (equal to that of their accelerations),
  ``|Gamma_i(f)| = |V_i(f)| / |V_{i-1}(f)|``, is read from the Fourier coefficient at ``f`` over
  whole periods after the transient. The string is L2 string stable when
  ``sup_f |Gamma_i(f)| <= 1``.

Everything runs in the core (``platoon.agent_index = 0``: no agent, every follower by
``platoon.controller``) on a straight road, with the configuration sections given.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from carfollow.env import CarFollowEnv, merge_sections
from carfollow.episode import Episode
from carfollow.metrics import l2, linf

__all__ = ["COLUMNS", "SWEEP_HZ", "Run", "analyse", "metrics_markdown", "plot", "simulate", "study", "sweep", "write"]

#: The frequencies of the sweep [Hz], log-spaced over the band where traffic waves live.
SWEEP_HZ = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
#: Acceleration amplitude of the leader's sine [m/s^2] (small: the linear regime).
SWEEP_ACCEL = 0.5
#: Time left for the transient after the sine starts [s], before the measured periods.
SWEEP_TRANSIENT = 40.0
#: Ratios above 1 by less than this count as 1 (the discretisation's noise floor).
TOLERANCE = 1e-3
#: Ratios are measured only where the car in front moves enough to measure against: its
#: spacing error at least ``E_FLOOR`` [m] at some point (a string that keeps every gap to within
#: a centimetre has nothing to amplify), its acceleration or speed amplitude at least
#: ``RELATIVE_FLOOR`` of the leader's (a wave damped by 26 dB is gone; what remains is the
#: simulation's numerical floor, whose ratios mean nothing).
E_FLOOR = 0.01
RELATIVE_FLOOR = 0.05

#: The diagnostics written to ``platoon.csv``, a row per follower and step.
COLUMNS = ("t", "gap", "spacing_error", "vx_leader", "vx_follower", "accel", "x_follower", "x_leader")


@dataclass
class Run:
    """One excitation episode of a platoon: every follower's record (the first behind the
    leader first; each also reads its predecessor, the leader for the first), the configuration
    it ran and, if it ended early, whose failure ended it."""

    episodes: list[Episode]
    config: dict[str, Any]
    failure: str | None

    @property
    def t(self) -> np.ndarray:
        return self.episodes[0].t

    @property
    def followers(self) -> int:
        return len(self.episodes)

    def rows(self, name: str) -> np.ndarray:
        """``(followers, steps)``: diagnostic ``name`` of every follower."""
        return np.stack([ep.column(name) for ep in self.episodes])

    def speeds(self) -> np.ndarray:
        """``(followers + 1, steps)``: the leader's speed, then each follower's."""
        return np.vstack([self.episodes[0].column("vx_leader"), self.rows("vx_follower")])

    def accels(self) -> np.ndarray:
        """``(followers + 1, steps)``: the leader's acceleration, then each follower's."""
        return np.vstack([self.episodes[0].column("accel_leader"), self.rows("accel")])


def _sections(followers: int, sections: dict[str, Any]) -> dict[str, Any]:
    platoon = {**sections.get("platoon", {}), "followers": followers, "agent_index": 0}
    return {**sections, "platoon": platoon}


def simulate(followers: int, sections: dict[str, Any], seed: int = 0) -> Run:
    """One excitation episode of ``followers`` followers with the configuration ``sections``
    (``excitation``, ``spacing``, ``platoon.controller``, ``actuators``, ...), played to its end
    in the core."""
    env = CarFollowEnv(scenario="excitation", **_sections(followers, sections))
    env._core.reset(seed)
    record = env._core.run_autopilots()
    episodes = [Episode.from_core(record, i) for i in range(followers)]
    failed = [f"follower {i + 1}: {ep.termination_reason}" for i, ep in enumerate(episodes) if ep.termination_reason]
    return Run(episodes, env.config, ", ".join(failed) if record[3] else None)


def _ratios(norms: list[float], gate: list[float], floor: float) -> list[float | None]:
    """Successive ratios ``norms[i + 1] / norms[i]``; ``None`` where ``gate[i]`` (the car in
    front's size of motion) is below ``floor``."""
    return [b / a if g >= floor else None for a, b, g in zip(norms, norms[1:], gate, strict=False)]


def _worst(ratios: list[float | None]) -> float | None:
    measured = [r for r in ratios if r is not None]
    return max(measured) if measured else None


def analyse(run: Run) -> dict[str, Any]:
    """The time-domain string-stability metrics of an excitation run (after ``settle``)."""
    keep = run.t >= run.config["excitation"]["settle"]
    dt = float(run.t[1] - run.t[0])
    e = run.rows("spacing_error")[:, keep]
    a = run.accels()[:, keep]
    e2, einf = [l2(x, dt) for x in e], [linf(x) for x in e]
    a2, ainf = [l2(x, dt) for x in a], [linf(x) for x in a]
    a_floor = RELATIVE_FLOOR * ainf[0]
    ratios = {
        "spacing_error_l2": _ratios(e2, einf, E_FLOOR),  # follower 2 over 1, 3 over 2, ...
        "spacing_error_linf": _ratios(einf, einf, E_FLOOR),
        "accel_l2": _ratios(a2, ainf, a_floor),  # follower 1 over the leader, 2 over 1, ...
        "accel_linf": _ratios(ainf, ainf, a_floor),
    }
    worst = {k: _worst(v) for k, v in ratios.items()}
    return {
        "followers": run.followers,
        "failure": run.failure,
        "spacing_error_l2": e2,
        "spacing_error_linf": einf,
        "accel_l2": a2,  # the leader's first
        "accel_linf": ainf,
        "ratios": ratios,
        "worst_ratio": worst,
        "head_to_tail_spacing_error_l2": e2[-1] / e2[0] if einf[0] >= E_FLOOR else None,
        "string_stable": run.failure is None and all(w is None or w <= 1.0 + TOLERANCE for w in worst.values()),
    }


def _coefficient(y: np.ndarray, t: np.ndarray, f: float) -> complex:
    y = y - y.mean()
    return complex(np.mean(y * np.exp(-2j * np.pi * f * t)))


def sweep(followers: int, sections: dict[str, Any], frequencies: tuple[float, ...] = SWEEP_HZ) -> dict[str, Any]:
    """``|Gamma_i(f)|`` for each follower and frequency: the sine's steady-state speed amplitude
    behind each car over the one in front (the leader for follower 1)."""
    gains, phases, failures = [], [], {}
    for f in frequencies:
        amplitude = min(1.0, SWEEP_ACCEL / (2 * np.pi * f))
        periods = max(2, math.ceil(20.0 * f))
        base = sections.get("excitation", {})
        settle = base.get("settle", 10.0)
        excitation = {**base, "kind": "sine", "frequency": f, "amplitude": amplitude}
        excitation["duration"] = settle + SWEEP_TRANSIENT + periods / f
        run = simulate(followers, merge_sections(sections, {"excitation": excitation}))
        if run.failure:
            failures[f"{f:g}"] = run.failure
            gains.append([math.nan] * followers)
            phases.append([math.nan] * followers)
            continue
        t = run.t
        window = t >= t[-1] - periods / f + 0.5 * (t[1] - t[0])
        c = [_coefficient(v[window], t[window], f) for v in run.speeds()]
        floor = RELATIVE_FLOOR * abs(c[0])
        gains.append([abs(b) / abs(a) if abs(a) >= floor else math.nan for a, b in zip(c, c[1:], strict=False)])
        phases.append([float(np.angle(b / a)) if abs(a) >= floor else math.nan for a, b in zip(c, c[1:], strict=False)])
    g = np.array(gains)
    measured = np.isfinite(g)
    sup = float(g[measured].max()) if measured.any() else math.nan
    at = float(frequencies[int(np.argwhere(g == sup)[0][0])]) if measured.any() else math.nan
    return {
        "frequencies_hz": list(frequencies),
        # [frequency][follower]; null where the wave reaching the car in front is below the floor
        "gain": [[None if math.isnan(x) else float(x) for x in row] for row in g],
        "phase_rad": [[None if math.isnan(x) else x for x in row] for row in phases],
        "sup_gain": sup,
        "sup_gain_at_hz": at,
        "failures": failures,
        "string_stable": not failures and sup <= 1.0 + TOLERANCE,
    }


def _fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:.3f}"


def metrics_markdown(m: dict[str, Any]) -> str:
    t, s = m["time_domain"], m.get("sweep")
    c = m["setup"]
    lines = [
        f"# String stability: {c['followers']} followers, {c['controller']}, h = {c['time_headway']:g} s",
        "",
        f"Excitation: {c['excitation']}; actuators: {c['actuators']}; V2V: {c['v2v']}.",
        "",
        "| follower | ‖e‖₂ [m·√s] | ‖e‖∞ [m] | ‖a‖₂ [m/s²·√s] | ‖a‖∞ [m/s²] "
        "| ‖e_i‖₂/‖e_i-1‖₂ | ‖a_i‖₂/‖a_i-1‖₂ | ‖a_i‖∞/‖a_i-1‖∞ |" + (" sup_f \\|Γ_i\\| |" if s else ""),
        "|---:|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if s else ""),
        f"| leader | | | {t['accel_l2'][0]:.3g} | {t['accel_linf'][0]:.3g} | | | |" + (" |" if s else ""),
    ]
    gains = np.array(s["gain"], dtype=float) if s else None
    r = t["ratios"]
    for i in range(t["followers"]):
        e_ratio = _fmt(r["spacing_error_l2"][i - 1]) if i else ""
        row = (
            f"| {i + 1} | {t['spacing_error_l2'][i]:.3g} | {t['spacing_error_linf'][i]:.3g} | "
            f"{t['accel_l2'][i + 1]:.3g} | {t['accel_linf'][i + 1]:.3g} | {e_ratio} | "
            f"{_fmt(r['accel_l2'][i])} | {_fmt(r['accel_linf'][i])} |"
        )
        if gains is not None:
            col = gains[:, i]
            row += f" {_fmt(float(np.nanmax(col)) if np.isfinite(col).any() else None)} |"
        lines.append(row)
    verdict = "string stable" if t["string_stable"] else "NOT string stable"
    lines += ["", f"Time domain: **{verdict}** (worst ratios: "
              + ", ".join(f"{k} {_fmt(v)}" for k, v in t["worst_ratio"].items()) + "; "
              f"— : the car in front moves less than the floor, {E_FLOOR:g} m of spacing error or "
              f"{RELATIVE_FLOOR:.0%} of the leader's acceleration)."]  # fmt: skip
    if t["failure"]:
        lines.append(f"The episode ended early: {t['failure']}.")
    if s:
        verdict = "string stable" if s["string_stable"] else "NOT string stable"
        lines.append(f"Frequency sweep ({s['frequencies_hz'][0]:g}-{s['frequencies_hz'][-1]:g} Hz): **{verdict}**, "
                     f"sup |Γ| = {s['sup_gain']:.3f} at {s['sup_gain_at_hz']:g} Hz.")  # fmt: skip
        for f, why in s["failures"].items():
            lines.append(f"The sweep at {f} Hz ended early: {why}.")
    return "\n".join(lines) + "\n"


def plot(run: Run, m: dict[str, Any], path: Path) -> None:
    """Speeds, spacing errors, a time-space diagram and the sweep's ``|Gamma(f)|``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n, t = run.followers, run.t
    colors = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, n))
    fig, ax = plt.subplots(2, 2, figsize=(12, 8), layout="constrained")
    ax[0, 0].plot(t, run.episodes[0].column("vx_leader"), color="k", lw=1.5, label="leader")
    for i in range(n):
        label = f"{i + 1}" if n <= 10 else None
        ax[0, 0].plot(t, run.episodes[i].column("vx_follower"), color=colors[i], lw=1, label=label)
        ax[0, 1].plot(t, run.episodes[i].column("spacing_error"), color=colors[i], lw=1)
    ax[0, 0].set(xlabel="t [s]", ylabel="speed [m/s]", title="speeds")
    ax[0, 0].legend(fontsize=7, ncol=2)
    ax[0, 1].set(xlabel="t [s]", ylabel="e_i = d_i - (r + h v_i) [m]", title="spacing errors")
    # Time-space diagram in a frame moving at the cruise speed: waves travel down the string.
    v0 = run.config["excitation"]["speed"]
    ax[1, 0].plot(t, run.episodes[0].column("x_leader") - v0 * t, color="k", lw=1.5)
    for i in range(n):
        ax[1, 0].plot(t, run.episodes[i].column("x_follower") - v0 * t, color=colors[i], lw=1)
    ax[1, 0].set(xlabel="t [s]", ylabel=f"x - {v0:g} t [m]", title="time-space diagram (moving frame)")
    s = m.get("sweep")
    if s:
        g = np.array(s["gain"], dtype=float)
        for i in range(n):
            ax[1, 1].semilogx(s["frequencies_hz"], g[:, i], "o-", color=colors[i], ms=3, lw=1)
        ax[1, 1].axhline(1.0, color="r", ls="--", lw=1)
        ax[1, 1].set(
            xlabel="f [Hz]",
            ylabel="|Γ_i(f)| = |V_i| / |V_i-1|",
            title=f"frequency sweep: sup |Γ| = {s['sup_gain']:.3f}",
        )
    else:
        ax[1, 1].set_axis_off()
    fig.suptitle(m["title"])
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(run: Run, m: dict[str, Any], out: Path) -> list[Path]:
    """metrics.json, metrics.md, platoon.png and the time series (platoon.csv, long format)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "metrics.json", out / "metrics.md", out / "platoon.png", out / "platoon.csv"]
    paths[0].write_text(json.dumps(m, indent=2, allow_nan=True) + "\n")
    paths[1].write_text(metrics_markdown(m))
    plot(run, m, paths[2])
    names = list(COLUMNS)
    table = np.column_stack(
        [np.repeat(np.arange(1, run.followers + 1), run.t.size)] + [run.rows(c).ravel() for c in names]
    )
    np.savetxt(paths[3], table, delimiter=",", header=",".join(["follower", *names]), comments="", fmt="%.9g")
    return paths


def study(followers: int, sections: dict[str, Any], with_sweep: bool = True) -> tuple[Run, dict[str, Any]]:
    """The excitation run, its metrics and (unless ``with_sweep`` is false) the sweep."""
    run = simulate(followers, sections)
    c = run.config
    m: dict[str, Any] = {
        "setup": {
            "followers": followers,
            "controller": c["platoon"]["controller"],
            "time_headway": c["spacing"]["time_headway"],
            "excitation": c["excitation"],
            "actuators": c["actuators"],
            "v2v": c["v2v"],
        },
        "time_domain": analyse(run),
    }
    if with_sweep:
        m["sweep"] = sweep(followers, sections)
    m["title"] = (
        f"{followers} followers, {c['platoon']['controller']}, h = {c['spacing']['time_headway']:g} s, "
        f"torque lag {c['actuators']['torque_lag']:g} s"
    )
    return run, m
