"""CSV answers: ``?format=csv`` or ``Accept: text/csv`` on list routes, for spreadsheets and notebooks."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from datetime import datetime
from typing import Any, Literal

from fastapi import Request
from fastapi.responses import Response

from app.clock import iso_utc

CSV_MEDIA_TYPE = "text/csv"
Format = Literal["json", "csv"]


def wants_csv(request: Request, format: str | None) -> bool:
    """``format=csv`` wins; else an Accept header that names text/csv before JSON."""
    if format is not None:
        return format == "csv"
    accept = request.headers.get("accept", "")
    return CSV_MEDIA_TYPE in accept and "application/json" not in accept


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, datetime):
        return iso_utc(value)
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str) and value[:1] in ("=", "+", "-", "@"):
        # A spreadsheet would run it as a formula (CSV injection): quote it as text.
        try:
            float(value)
        except ValueError:
            return "'" + value
    return value


def csv_response(
    columns: Sequence[str],
    rows: Iterable[Sequence[Any]],
    filename: str,
    headers: dict[str, str] | None = None,
) -> Response:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(value) for value in row])
    return Response(
        buffer.getvalue(),
        media_type=f"{CSV_MEDIA_TYPE}; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{filename}"', **(headers or {})},
    )
