"""Reading numbers from CSV rows with errors that name the file, line and column."""

from __future__ import annotations

import math
from pathlib import Path


def csv_number(row: dict[str, str], key: str, path: Path, line: int, error: type[Exception] = ValueError) -> float:
    """The finite float in column ``key`` of ``row`` (line ``line`` of ``path``); raises ``error`` otherwise."""
    text = row.get(key, "")
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise error(f"{path}:{line}: column '{key}' must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise error(f"{path}:{line}: column '{key}' must be finite, got {text!r}")
    return value
