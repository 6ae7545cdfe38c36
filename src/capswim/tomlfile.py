"""Reading TOML: the package's one reader of TOML files, and its one ``tomllib`` fallback.

:func:`read_toml` reads a file and raises one error, of the caller's type,
whose one line names the file and what is wrong (it cannot be read, it is not
UTF-8, it is not TOML); :func:`loads` parses text (a ``--set`` value, a
written file read back). ``tomllib`` on Python 3.11 and later, ``tomli``
before. Writing is ``tomli_w``'s.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["TOMLDecodeError", "loads", "read_toml"]

#: What :func:`loads` raises on text that is not TOML.
TOMLDecodeError = tomllib.TOMLDecodeError


def loads(text: str) -> dict[str, Any]:
    """The TOML document ``text`` as a nested dict (:data:`TOMLDecodeError` if it is not one)."""
    return tomllib.loads(text)


def read_toml(path: str | Path, label: str, *, error: type[Exception] = ValueError,
              prefix: str = "", advice: str = "") -> dict[str, Any]:
    """The TOML file ``path`` as a nested dict.

    Raises ``error`` with one line: ``{prefix}cannot read {label}: why`` (an
    OSError's reason, or "not UTF-8 text (...)") or ``{prefix}{label} is not
    valid TOML: why``, then ``; {advice}`` if given. ``label`` names the file
    for the reader, e.g. ``"config file 'a.toml'"``.
    """
    tail = f"; {advice}" if advice else ""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{prefix}cannot read {label}: {exc.strerror or exc}{tail}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{prefix}cannot read {label}: not UTF-8 text ({exc.reason}){tail}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{prefix}{label} is not valid TOML: {exc}{tail}") from None
