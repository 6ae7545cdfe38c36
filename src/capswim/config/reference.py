"""The tables of docs/config.md, written from the key table.

:func:`section_table` renders one section's rows of
:data:`capswim.config.keys.KEYS` (key, meaning, type, unit, default,
allowed), :func:`presets_table` what each preset sets, and
:func:`with_tables` puts them in place of the tables of a docs/config.md text
(the first table after each ``## `[section]``` heading and after
``## Presets``), leaving every other line as it is. A test holds the document
to ``with_tables(document)``; ``python -m capswim.config.reference
docs/config.md`` rewrites it after a change of the table.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from .keys import KEYS, PRESET, SECTIONS, Key, keys_of
from .presets import DEFAULT_PRESET, PRESET_NAMES

__all__ = ["value_text", "section_table", "presets_table", "with_tables"]


def value_text(value: Any) -> str:
    """A value as docs/config.md writes it: ``true``, ``"text"``, ``[1.0, 0.0, 0.0]`` in
    code style, numbers as Python writes them, ``unset`` for None."""
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, (list, tuple)):
        return "`[" + ", ".join(repr(float(v)) for v in value) + "]`"
    return repr(value)


def _default_cell(key: Key) -> str:
    return "preset" if key.default is PRESET else value_text(key.default) + key.default_note


def _row(key: Key) -> str:
    unit = f"`{key.unit}`" if key.unit else "–"
    cells = [f"`{key.name}`", key.meaning, key.rule.type_name, unit, _default_cell(key),
             key.rule.doc + key.allowed_note]
    return "| " + " | ".join(cells) + " |"


def section_table(section: str) -> list[str]:
    """The lines of the key table of ``section``."""
    return ["| key | meaning | type | unit | default | allowed |",
            "|---|---|---|---|---|---|", *(_row(k) for k in keys_of(section))]


def _mesh_note(level: int) -> str:
    def spaced(n: int) -> str:
        return f"{n:,}".replace(",", " ")

    return f"{spaced(10 * 4 ** level + 2)} nodes, {spaced(20 * 4 ** level)} triangles"


def _preset_cell(key: Key, preset: str) -> str:
    value = key.presets[preset]
    text = value_text(value)
    note = key.preset_notes.get(preset) or (_mesh_note(value) if key.name == "mesh_level" else "")
    return f"{text} ({note})" if note else text


def presets_table() -> list[str]:
    """The lines of the table of what each preset sets."""
    head = [f"`{p}` (default)" if p == DEFAULT_PRESET else f"`{p}`" for p in PRESET_NAMES]
    rows = [f"| `{k.dotted}` | " + " | ".join(_preset_cell(k, p) for p in PRESET_NAMES) + " |"
            for k in KEYS if k.presets]
    return ["| key | " + " | ".join(head) + " |", "|---|" + "---|" * len(PRESET_NAMES), *rows]


def _tables() -> dict[str, list[str]]:
    """Heading prefix -> the table that follows it."""
    out = {"## Presets": presets_table()}
    out.update({f"## `[{s}]`": section_table(s) for s in SECTIONS})
    return out


def with_tables(text: str) -> str:
    """``text`` (docs/config.md) with its key and preset tables rendered from the key table.

    Raises ValueError when a heading or its table is missing.
    """
    lines = text.splitlines()
    for heading, table in _tables().items():
        at = next((i for i, ln in enumerate(lines) if ln.startswith(heading)), None)
        if at is None:
            raise ValueError(f"docs/config.md has no heading {heading!r}")
        start = next((i for i in range(at + 1, len(lines)) if lines[i].startswith("|")), None)
        if start is None or any(ln.startswith("## ") for ln in lines[at + 1:start]):
            raise ValueError(f"docs/config.md has no table under {heading!r}")
        end = start
        while end < len(lines) and lines[end].startswith("|"):
            end += 1
        lines[start:end] = table
    return "\n".join(lines) + ("\n" if text.endswith("\n") else "")


def main(argv: list[str] | None = None) -> int:
    """Rewrite the tables of the docs/config.md named in ``argv`` (default that file)."""
    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0] if args else "docs/config.md")
    path.write_text(with_tables(path.read_text(encoding="utf-8")), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
