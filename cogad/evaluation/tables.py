"""Markdown table cells shared by the open- and closed-loop tables: a value that was not measured
reads as NOT_MEASURED, explained under the table, never as `nan`."""
from __future__ import annotations

import math

NOT_MEASURED = "n/a"


def cell(value, spec: str = ".2f", scale: float = 1.0) -> str:
    """value * scale formatted by spec, or NOT_MEASURED for a missing or non-finite value."""
    if value is None or not math.isfinite(float(value)):
        return NOT_MEASURED
    return format(float(value) * scale, spec)


def has_unmeasured(lines: list[str]) -> bool:
    return any(f"| {NOT_MEASURED} " in line for line in lines)
