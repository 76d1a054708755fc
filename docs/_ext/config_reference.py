"""The configuration reference, generated from the core at docs build time so that it cannot
drift from what the core accepts:

- the sections, fields and defaults are ``carfollow.default_config()``;
- each field's allowed range is the core's own validation, asked: the field is set to an invalid
  value (NaN for numbers, an unknown name for strings) and the ``ConfigError`` that
  ``carfollow.validate_config`` raises states what is allowed (in every scenario whose
  validation reads the section, when the range depends on the scenario);
- each field's description and unit are the doc comment of its Rust definition (the text a
  ``cargo doc`` reader sees), found by following the types from ``Config`` down.

A field without a doc comment, or one whose range cannot be read, is an error: the build fails.
"""

from __future__ import annotations

import copy
import functools
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from carfollow import _core
from carfollow.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "rust_core" / "src"

#: Scenarios whose validation reads a section beyond the default one's (probed in turn).
SCENARIOS_OF = {"protocol": ["ccrs", "ccrm", "ccrb", "cut_in", "cut_out"]}
#: Sections whose value is absent by default, probed with a value of their own.
OPTIONAL_SECTIONS: dict[str, dict[str, Any]] = {"residual": {"base": "smc"}, "safety": {}}
DEFAULT_SCENARIO = _core.default_config()["scenario"]


@dataclass
class Field:
    path: str
    rust_type: str
    doc: str
    #: The unit of its value (a channel's field in the channel's unit).
    unit: str
    default: Any
    #: What the validation allows, per scenario whose validation reads the field.
    allowed_in: dict[str, str]

    @property
    def allowed(self) -> str:
        """One range when every scenario that reads the field allows the same, the default
        scenario among them; else the range of each scenario."""
        values = set(self.allowed_in.values())
        if len(values) == 1 and DEFAULT_SCENARIO in self.allowed_in:
            return values.pop()
        return "; ".join(f"{s}: {a}" for s, a in self.allowed_in.items())


# -- the Rust definitions ----------------------------------------------------------------------

_STRUCT = re.compile(r"((?:#\[[^\n]*\]\s*)*)pub struct (\w+)(?:<[^>]*>)?\s*\{(.*?)\n\}", re.S)
_ENUM = re.compile(r"pub enum (\w+)\s*\{(.*?)\n\}", re.S)
_FIELD = re.compile(
    r"((?:[ \t]*///[^\n]*\n)+)(?:[ \t]*#\[[^\n]*\]\n)*[ \t]*(?:pub(?:\([^)]*\))? )?(\w+): ([^\n]+?),?\n"
)
_VARIANT = re.compile(r"((?:[ \t]*///[^\n]*\n)+)(?:[ \t]*#\[[^\n]*\]\n)*[ \t]*(\w+),?\n")


def _doc(lines: str) -> str:
    text = " ".join(line.strip().removeprefix("///").strip() for line in lines.strip().splitlines())
    # Rust intra-doc links read as plain names here; a module path as its last name.
    text = re.sub(r"\[`([^`]+)`\](?:\([^)]*\))?", r"`\1`", text)
    return re.sub(r"`crate::(?:\w+::)*(\w+)`", r"`\1`", text)


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


@functools.cache
def rust_definitions() -> tuple[dict[str, dict[str, tuple[str, str]]], dict[str, dict[str, str]]]:
    """Every deserializable struct's fields as ``{struct: {field: (type, doc)}}`` and every
    enum's variants as ``{enum: {snake_name: doc}}``, from the core's sources."""
    structs: dict[str, dict[str, tuple[str, str]]] = {}
    enums: dict[str, dict[str, str]] = {}
    for path in sorted(SRC.rglob("*.rs")):
        text = path.read_text()
        for attrs, name, body in _STRUCT.findall(text):
            if "Deserialize" in attrs and "$" not in body:
                structs[name] = {f: (t.strip(), _doc(d)) for d, f, t in _FIELD.findall(body + "\n")}
        for name, body in _ENUM.findall(text):
            enums.setdefault(name, {_snake(v): _doc(d) for d, v in _VARIANT.findall(body + "\n")})
        # VehicleParams and VehicleOverrides are written once, as the vehicle_params! list.
        m = re.search(r"^vehicle_params! \{(.*?)\n\}", text, re.S | re.M)
        if m:
            fields = {f: (t.split("=")[0].strip(), _doc(d)) for d, f, t in _FIELD.findall(m.group(1) + "\n")}
            structs["VehicleParams"] = fields
            structs["VehicleOverrides"] = {f: (f"Option<{t}>", d) for f, (t, d) in fields.items()}
    return structs, enums


def _inner(rust_type: str) -> str:
    """The struct or enum a field's type names (through Option and Vec)."""
    while m := re.fullmatch(r"(?:Option|Vec)<(.*)>", rust_type):
        rust_type = m.group(1)
    return rust_type


# -- the ranges, from the validation ----------------------------------------------------------


def _probes(rust_type: str, enums: dict[str, dict[str, str]]) -> list[Any]:
    """Invalid values for a field of this Rust type, the first ones the validation refuses."""
    inner = _inner(rust_type)
    if m := re.fullmatch(r"\((f64(?:, f64)+)\)", inner):
        return [[math.nan] * len(m.group(1).split(","))]
    if inner in ("f64", "f32"):
        return [math.nan]
    if inner in ("u32", "u64", "usize"):
        return [0, 10**6]
    if inner == "bool":
        return ["?"]
    # Enums, names and sets of names.
    return ["?", ["?"]]


def _allowed_from(message: str, path: str) -> str | None:
    m = re.search(r"allowed:? (.*)$", message)
    if m and path.split(".")[-1] in message:
        return m.group(1).strip()
    m = re.search(r"expected (one of .*|`[^`]+` or `[^`]+`)$", message)
    if m:
        return m.group(1).replace("one of ", "")
    if "expected true or false" in message:
        return "true, false"
    return None


def allowed(config: dict[str, Any], path: tuple[str, ...], probes: list[Any], scenarios: list[str]) -> dict[str, str]:
    """What the core's validation allows for the field at ``path`` in each of ``scenarios``
    whose validation reads it: the range its error states."""
    found: dict[str, str] = {}
    for scenario in scenarios:
        cfg = copy.deepcopy(config)
        cfg["scenario"] = scenario
        node = cfg
        for key in path[:-1]:
            node = node[key]
        for probe in probes:
            node[path[-1]] = probe
            try:
                _core.validate_config(cfg)
            except ConfigError as e:
                text = _allowed_from(str(e), ".".join(path))
                if text is not None:
                    found.setdefault(scenario, text)
    return found


# -- the reference -----------------------------------------------------------------------------


def fields() -> dict[str, list[Field]]:
    """Every section's fields with type, doc, default and allowed range."""
    structs, enums = rust_definitions()
    config = _core.default_config()
    top = structs["Config"]
    out: dict[str, list[Field]] = {}

    def walk(
        section: str, struct: str, values: dict[str, Any], path: tuple[str, ...], base: dict[str, Any], of: str = ""
    ) -> None:
        for name, (rust_type, doc) in structs[struct].items():
            if name not in values:
                raise RuntimeError(f"{struct}.{name} is in the Rust source but not in the default configuration")
            value = values[name]
            inner = _inner(rust_type)
            if inner in structs and value is None and rust_type.startswith("Option<"):
                # An optional sub-section, off by default: its fields as `{}` turns it on.
                on = copy.deepcopy(base)
                node = on
                for key in path:
                    node = node[key]
                node[name] = {}
                value = _core.validate_config(on)
                for key in (*path, name):
                    value = value[key]
                node[name] = value
                walk(section, inner, value, (*path, name), on, unit(doc))
                continue
            if inner in structs and isinstance(value, dict):
                walk(section, inner, value, (*path, name), base, unit(doc))
                continue
            scenarios = [DEFAULT_SCENARIO, *SCENARIOS_OF.get(section, [])]
            full = ".".join((*path, name))
            if not doc:
                raise RuntimeError(f"{full} has no doc comment in the Rust source")
            if rust_type.startswith("Vec<"):
                rng = {s: f"a list of `{inner}`" for s in scenarios}
            else:
                rng = allowed(base, (*path, name), _probes(rust_type, enums), scenarios)
            if not rng:
                raise RuntimeError(f"{full}: the validation states no range for an invalid value")
            own = unit(doc)
            if "unit" in own:
                own = own.replace("unit", of)
            elif not own and "signal's unit" in doc:
                own = of
            out.setdefault(section, []).append(Field(full, rust_type, doc, own, value, rng))

    for section, (rust_type, _doc_text) in top.items():
        inner = _inner(rust_type)
        value = config.get(section)
        if section in OPTIONAL_SECTIONS and value is None:
            base = copy.deepcopy(config)
            base[section] = OPTIONAL_SECTIONS[section]
            value = _core.validate_config(base)[section]
            walk(section, inner, value, (section,), base)
        elif inner in structs and isinstance(value, dict):
            walk(section, inner, value, (section,), config)
    return out


def unit(doc: str) -> str:
    m = re.search(r"\[([^\]\[]*(?:m|s|Hz|kg|rad|N|%|g|unit)[^\]\[]*)\]", doc)
    return m.group(1) if m else ""


def _fmt(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return f'"{value}"'
    return str(value)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def markdown() -> str:
    """The reference as MyST markdown: the top-level values, then a table per section."""
    structs, enums = rust_definitions()
    top = structs["Config"]
    config = _core.default_config()
    lines = [
        "# Configuration reference",
        "",
        "Generated from the core when these docs are built: every section and field of",
        "`carfollow.default_config()` with its default, the range the core's validation allows (read",
        "from the error it raises on an invalid value, so it is the validation's own) and the",
        "description and unit of its Rust definition. Pass any subset as keyword arguments of",
        "`gym.make` (one dict per section); unknown keys and out-of-range values raise",
        "`carfollow.ConfigError` naming the field and this range.",
        "",
        "```python",
        "import gymnasium as gym",
        "import carfollow",
        "",
        'env = gym.make("carfollow/Random-v0", vehicle={"mass": 1800.0}, sensors={"lidar": {"noise_std": 0.1}})',
        'print(carfollow.validate_config({"vehicle": {"mass": 1800.0}})["vehicle"]["mass"])',
        "```",
        "",
    ]
    for name in ("scenario", "observation"):
        rust_type, doc = top[name]
        lines += [f"## `{name}`", "", f"{doc} Default `{_fmt(config[name])}`.", "", "| value | meaning |", "|---|---|"]
        lines += [f"| `{v}` | {_cell(d)} |" for v, d in enums[_inner(rust_type)].items()]
        lines.append("")
    for section, rows in fields().items():
        doc = top[section][1]
        lines += [
            f"## `{section}`",
            "",
            doc,
            "",
            "| field | default | allowed | unit | description |",
            "|---|---|---|---|---|",
        ]
        for f in rows:
            choices = enums.get(_inner(f.rust_type))
            desc = f.doc
            if choices:
                desc += " " + "; ".join(f"`{v}`: {d}" for v, d in choices.items() if d)
            lines.append(
                f"| `{f.path}` | `{_fmt(f.default)}` | {_cell(f.allowed) or '(see description)'} | "
                f"{_cell(f.unit)} | {_cell(desc)} |"
            )
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown())
