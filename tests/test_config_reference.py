"""The configuration reference the docs generate: every field of the default configuration, with
the range that the core's validation enforces, checked from the other side (a value just beyond
each stated end is refused, naming the field)."""

from __future__ import annotations

import copy
import math
import re
import sys
from pathlib import Path
from typing import Any

import pytest

import carfollow

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "docs" / "_ext"))
import config_reference  # noqa: E402

FIELDS = config_reference.fields()
ROWS = {f.path: f for rows in FIELDS.values() for f in rows}


def leaves(d: dict[str, Any], path: tuple[str, ...] = ()) -> list[str]:
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += leaves(v, (*path, k))
        elif path:
            out.append(".".join((*path, k)))
    return out


def test_every_field_of_the_default_configuration_is_documented_with_a_range() -> None:
    config = carfollow.default_config()
    assert set(leaves(config)) <= set(ROWS), sorted(set(leaves(config)) - set(ROWS))
    # The residual and safety sections are absent by default and documented from their defaults.
    assert {"residual.base", "residual.scale", "safety.min_gap", "safety.gamma"} <= set(ROWS)
    for f in ROWS.values():
        assert f.doc and f.allowed, f.path
    assert ROWS["vehicle.mass"].allowed == "[50, 100000]"
    assert ROWS["vehicle.mass"].unit == "kg"
    # A channel's fields are in the channel's unit.
    assert ROWS["observer.dxr.gain"].unit == "m/s^2" and ROWS["observer.psi_r.initial_error"].unit == "rad"
    assert ROWS["sensors.lidar.noise_std"].unit == "m" and ROWS["sensors.stereo.noise_std"].unit == "rad"
    assert ROWS["road.surface"].allowed == "`dry`, `wet`, `snow`, `ice`"
    # A range that depends on the scenario is given per scenario.
    assert "ccrs: [10, 80]" in ROWS["protocol.speed"].allowed


#: An interval as the core states it: "[a, b]", "(0, inf)", "[-1, 0)".
INTERVAL = re.compile(r"^([\[(])(-?[\d.e+]+|-inf), (-?[\d.e+]+|inf)([\])])$")


def numeric() -> list[tuple[config_reference.Field, str]]:
    out = []
    for f in ROWS.values():
        for scenario, allowed in f.allowed_in.items():
            if INTERVAL.match(allowed) and config_reference._inner(f.rust_type) == "f64":
                out.append((f, scenario))
    return out


@pytest.mark.parametrize(("field", "scenario"), numeric(), ids=[f"{f.path}-{s}" for f, s in numeric()])
def test_a_value_beyond_each_stated_end_is_refused_naming_the_field(
    field: config_reference.Field, scenario: str
) -> None:
    m = INTERVAL.match(field.allowed_in[scenario])
    assert m is not None
    lo, hi = float(m.group(2)), float(m.group(3))
    path = field.path.split(".")
    base = carfollow.default_config()
    base["scenario"] = scenario
    if path[0] in config_reference.OPTIONAL_SECTIONS:
        base[path[0]] = config_reference.OPTIONAL_SECTIONS[path[0]]
    closed = {lo: m.group(1) == "[", hi: m.group(4) == "]"}

    def with_value(value: float) -> dict[str, Any]:
        cfg = copy.deepcopy(base)
        node = cfg
        for key in path[:-1]:
            node = node.setdefault(key, {}) if node.get(key) is None else node[key]  # optional sub-sections
        node[path[-1]] = value
        return cfg

    for bound, outward in ((lo, -1.0), (hi, 1.0)):
        if math.isinf(bound):
            continue
        step = max(1e-6, abs(bound) * 1e-6)
        with pytest.raises(carfollow.ConfigError, match=re.escape(field.path)):
            carfollow.validate_config(with_value(bound + outward * step))
        # The end itself (or just inside an open one) is not refused for this field's range (a
        # rule that couples it to another field may still refuse it).
        inside = bound if closed[bound] else bound - outward * step
        try:
            carfollow.validate_config(with_value(inside))
        except carfollow.ConfigError as e:
            assert "out of range" not in str(e) or not str(e).startswith(field.path + " ="), str(e)
