"""docs/config.md, generated from the settings schema: every key with its type, unit,
default, range and help, then what each scenario sets.

    python -m bench.settings.reference > docs/config.md     # write it
    python -m bench.settings.reference --check docs/config.md   # exit 1 if it differs

tests/test_config.py keeps the file equal to this text.
"""

from __future__ import annotations

import sys
import typing
from pathlib import Path as FsPath
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from bench.settings._schema import bounds, components, range_end, subsection, unwrap
from bench.settings._types import Components3
from bench.settings.load import load_scenario, toml_value
from bench.settings.model import Settings
from bench.settings.sections import SCENARIOS

HEADER = """# Configuration reference

Generated from the settings schema (`bench/settings/`) by
`python -m bench.settings.reference`; do not edit by hand. The rules (layers,
`--set`, scenarios, errors) are in the README's "Configuration" section and
`shared/spec/cli.md`.

A value outside its range, an unknown key, a wrong type, `nan` or `inf` stop the run
with exit 2 and one line naming the key. Vectors take a list in order or a table by
component name (`{ x = 1, y = 2, z = 3 }`, missing components 0); maps (misalignments,
sway) a table by name or a list in order.
"""


def _range(info: FieldInfo, ann: Any) -> str:
    bare, meta = unwrap(ann)
    items = list(info.metadata) + meta
    if typing.get_origin(bare) is list:  # a vector: the range of its items
        item = typing.get_args(bare)[0]
        items += unwrap(item)[1]
    if typing.get_origin(bare) is typing.Literal:
        return ", ".join(f"`{a}`" for a in typing.get_args(bare))
    b = bounds(items)
    lo = "" if b.lo is None else f"> {range_end(b.lo)}" if b.lo_strict else range_end(b.lo)
    hi = "" if b.hi is None else f"< {range_end(b.hi)}" if b.hi_strict else range_end(b.hi)
    if lo and hi:
        return f"{lo} .. {hi}" if not b.lo_strict else f"{lo}, <= {hi}"
    return lo or hi


def _type(ann: Any, meta: list) -> str:
    bare, more = unwrap(ann)
    comps = components([*meta, *more])
    if comps is not None:
        return "[" + ", ".join(comps.names) + "]"
    if isinstance(bare, type) and issubclass(bare, Components3):
        return "{" + ", ".join(bare.model_fields) + "}"
    if typing.get_origin(bare) is typing.Literal:
        return "choice"
    if typing.get_origin(bare) is list:
        return "list"
    return {float: "number", int: "integer", str: "string", bool: "boolean"}.get(bare, "?")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _section(name: str, model: type[BaseModel], default: BaseModel | None,
             optional: bool) -> list[str]:
    doc = (model.__doc__ or "").strip().replace("\n    ", " ").replace("\n", " ")
    out = ["", f"## [{name}]", "", doc]
    if optional:
        out += ["", "Absent unless the scenario or the file gives it (real hardware: "
                "absent); given, its keys default as below."]
    out += ["", "| key | type | unit | default | range | help |", "|---|---|---|---|---|---|"]
    subs = []
    instance = default if default is not None else model()
    for field, info in model.model_fields.items():
        key = info.alias or field
        bare, _ = unwrap(info.annotation)
        sub = subsection(info.annotation)
        if sub is not None:
            subs.append((f"{name}.{key}", sub, getattr(instance, field),
                         type(None) in typing.get_args(info.annotation)))
            continue
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        value = getattr(instance, field)
        value = value.model_dump() if isinstance(value, BaseModel) else value
        rng = _range(info, info.annotation)
        if isinstance(bare, type) and issubclass(bare, Components3):
            first = next(iter(bare.model_fields.values()))
            rng = _range(first, first.annotation)
        note = str(extra.get("note") or "")
        help_text = (info.description or "") + (f"; {note}" if note else "")
        out.append(f"| `{key}` | {_type(info.annotation, list(info.metadata))} | "
                   f"{extra.get('unit', '')} | `{_cell(toml_value(value))}` | "
                   f"{_cell(rng)} | {_cell(help_text)} |")
    for sub_name, sub_model, sub_default, sub_optional in subs:
        out += _section(sub_name, sub_model, sub_default, sub_optional)
    return out


def _scenarios() -> list[str]:
    out = ["", "## Scenarios", "",
           "`sim.scenario` layers one of these files (`bench/settings/scenarios/`) over the "
           "defaults above; the file and `--set` override it. Each sets:", ""]
    from bench.settings.load import read_toml

    for name in SCENARIOS:
        text = read_toml(FsPath(__file__).parent / "scenarios" / f"{name}.toml")
        out.append(f"- `{name}`: {text.get('description', '')}.")
        layer = load_scenario(name)
        for section, values in _flat(layer).items():
            keys = ", ".join(f"`{k}`" for k in values) or "present, keys at their defaults"
            out.append(f"  - `[{section}]`: {keys}")
    return out


def _flat(layer: dict) -> dict[str, dict]:
    """A scenario's sections (``sim``, ``sim.noise``, ...) and the keys each sets."""
    out: dict[str, dict] = {}
    for k, v in layer.items():
        plain = {kk: x for kk, x in v.items() if not isinstance(x, dict)}
        if plain:
            out[k] = plain
        out.update({f"{k}.{kk}": x for kk, x in v.items() if isinstance(x, dict)})
    return out


def reference_markdown() -> str:
    """The whole reference as Markdown."""
    lines = HEADER.rstrip("\n").split("\n")
    for field, info in Settings.model_fields.items():
        bare, _ = unwrap(info.annotation)
        if field == "procedure":
            lines += ["", "## Procedures", "",
                      "One section per procedure, named as on the command line."]
            for pf, pinfo in bare.model_fields.items():
                pbare, _ = unwrap(pinfo.annotation)
                lines += _section(f"procedure.{pinfo.alias or pf}", pbare, None, False)
            continue
        lines += _section(field, bare, None, False)
    lines += _scenarios()
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    text = reference_markdown()
    if args[:1] == ["--check"]:
        path = FsPath(args[1] if len(args) > 1 else "docs/config.md")
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            print(f"{path} differs from the schema: run python -m bench.settings.reference "
                  f"> {path}", file=sys.stderr)
            return 1
        return 0
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
