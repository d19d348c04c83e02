"""Reading the project's TOML files (scenarios, sweeps) with one clear error per fault.

Every failure a file can bring — missing, a directory, not UTF-8, not TOML, nested too
deeply for the parser — becomes the caller's error class (a ``ValueError``) naming the
file; a UTF-8 byte-order mark is accepted (editors on some systems write one).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any


def read_toml(path: Path, error: type[Exception], what: str,
              not_found_hint: str = "") -> dict[str, Any]:
    """The table in ``path``; ``what`` names the kind of file in messages."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise error(f"{what} file {str(path)!r} not found{not_found_hint}") from None
    except IsADirectoryError:
        raise error(f"{what} file {str(path)!r} is a directory, not a file") from None
    except OSError as exc:
        raise error(f"cannot read {what} file {str(path)!r}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start}: {raw[exc.start:exc.start + 1]!r}"
                    f"); save the {what} file as UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        raise error(f"{path}: nested too deeply to parse (tables or arrays within each other "
                    f"hundreds of levels deep)") from None


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + "".join(_ESCAPE.get(c, c if c >= " " else f"\\u{ord(c):04x}")
                             for c in v) + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} to TOML")


_ESCAPE = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r"}


def _key(k: str) -> str:
    bare = k and all(c.isalnum() and c.isascii() or c in "-_" for c in k)
    return k if bare else _value(k)


def dumps(data: dict[str, Any]) -> str:
    """``data`` (tables of scalars, arrays and tables) as TOML text that ``tomllib``
    reads back equal (the files the tools write: tuned scenarios)."""
    lines: list[str] = []

    def table(d: dict[str, Any], prefix: str) -> None:
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in d.items() if isinstance(v, dict)}
        if prefix and (scalars or not subs):
            lines.append(f"\n[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in subs.items():
            table(v, f"{prefix}.{_key(k)}" if prefix else _key(k))

    table(data, "")
    return "\n".join(lines).lstrip("\n") + "\n"
