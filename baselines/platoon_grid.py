"""String stability across controllers, powertrain lags and time headways.

    python baselines/platoon_grid.py --followers 8 --out results/platoon_grid.md

For every controller (smc, cacc, pd, idm), torque lag (0, 0.2, 0.5 s) and time headway (0.6,
1.0, 2.0 s), runs ``carfollow platoon``'s study (a brake of the leader and the frequency sweep)
and tabulates sup_f |Gamma(f)| (the worst amplitude ratio of successive cars' speeds) and the
verdict. Writes a markdown table and the numbers as JSON beside it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from carfollow import string_stability

CONTROLLERS = ("smc", "cacc", "pd", "idm")
LAGS = (0.0, 0.2, 0.5)
HEADWAYS = (0.6, 1.0, 2.0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--followers", type=int, default=8, help="followers behind the leader (default 8)")
    p.add_argument("--out", type=Path, default=Path("results/platoon_grid.md"))
    args = p.parse_args()
    rows, data = [], {}
    head = " | ".join(f"τ = {lag:g} s, h = {h:g} s" for lag in LAGS for h in HEADWAYS)
    lines = [f"| controller | {head} |", "|---|" + "---:|" * (len(LAGS) * len(HEADWAYS))]
    for controller in CONTROLLERS:
        cells = []
        for lag in LAGS:
            for h in HEADWAYS:
                sections = {
                    "platoon": {"controller": controller},
                    "spacing": {"time_headway": h},
                    "actuators": {"torque_lag": lag},
                    "excitation": {"kind": "brake"},
                }
                _, m = string_stability.study(args.followers, sections)
                s = m["sweep"]
                data[f"{controller} lag={lag:g} h={h:g}"] = {
                    "sup_gain": s["sup_gain"],
                    "at_hz": s["sup_gain_at_hz"],
                    "sweep_stable": s["string_stable"],
                    "time_domain_stable": m["time_domain"]["string_stable"],
                    "worst_ratio": m["time_domain"]["worst_ratio"],
                    "failure": m["time_domain"]["failure"] or s["failures"] or None,
                }
                mark = "" if s["string_stable"] else " ✗"
                cells.append(f"{s['sup_gain']:.2f}{mark}")
                verdict = "" if s["string_stable"] else "  NOT string stable"
                print(f"{controller:5s} lag {lag:g} s h {h:g} s: sup |Gamma| {s['sup_gain']:.3f} "
                      f"at {s['sup_gain_at_hz']:g} Hz{verdict}", flush=True)  # fmt: skip
        rows.append(f"| {controller} | " + " | ".join(cells) + " |")
    lines += rows
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    args.out.with_suffix(".json").write_text(json.dumps({"followers": args.followers, "cases": data}, indent=2) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
