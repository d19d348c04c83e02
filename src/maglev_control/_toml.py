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
