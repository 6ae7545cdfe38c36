"""The presets and the resolution order: defaults <- preset <- file <- overrides.

A preset sets the keys that decide the resolution and the cost of a run (the
mesh levels, the contact law, the time step and the output intervals); their
values are the ``presets`` of those rows of the key table
(:data:`capswim.config.keys.KEYS`), read here into :data:`PRESETS`. Every
other key has its default (:data:`capswim.config.keys.DEFAULTS`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from .keys import DEFAULTS, SECTIONS, keys_of

__all__ = ["PRESET_NAMES", "DEFAULT_PRESET", "PRESETS", "merged"]

#: The presets, in the order docs/config.md shows them.
PRESET_NAMES = ("quick", "paper")
#: The preset a configuration gets when none is named.
DEFAULT_PRESET = "quick"

#: What each preset sets: ``PRESETS[preset][section][name]``.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    p: {s: {k.name: k.presets[p] for k in keys_of(s) if p in k.presets}
        for s in SECTIONS if any(p in k.presets for k in keys_of(s))}
    for p in PRESET_NAMES}


def merged(preset: str, layers: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Every key's value: the defaults, then ``preset``'s values, then each of ``layers``
    (nested dicts as read from TOML; a top-level ``"preset"`` is skipped), later winning."""
    out = {s: dict(DEFAULTS.get(s, {})) for s in SECTIONS}
    for layer in (PRESETS[preset], *layers):
        for section, body in layer.items():
            if section != "preset":
                out[section].update(body)
    return out
