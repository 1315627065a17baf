"""Routes for the damage index per window and the DAF-velocity pattern."""

from __future__ import annotations

from typing import Annotated

import orjson
from fastapi import APIRouter, Query, Request, Response

from app.api.csv_export import Format, csv_response, wants_csv
from app.api.deps import BridgeId, ReadSessionDep
from app.api.schemas.baselines import VehicleClass
from app.api.schemas.common import UtcDatetime, check_period
from app.api.schemas.damage import DafPattern, DamageIndexPage
from app.clock import iso_utc
from app.services import views
from app.services.bridges import require_bridge

router = APIRouter(prefix="/v1/bridges/{bridge_id}", tags=["damage index"])

MAX_WINDOWS_PAGE = 2000

Start = Annotated[UtcDatetime | None, Query(description="ISO 8601 with a zone; inclusive.")]
End = Annotated[UtcDatetime | None, Query(description="ISO 8601 with a zone; exclusive.")]


@router.get("/damage-index", response_model=DamageIndexPage, responses={404: {}, 422: {}})
def damage_index(
    request: Request,
    bridge_id: BridgeId,
    session: ReadSessionDep,
    start: Start = None,
    end: End = None,
    limit: Annotated[int, Query(ge=1, le=MAX_WINDOWS_PAGE)] = 400,
    cursor: Annotated[UtcDatetime | None, Query(description="`next` of the previous page.")] = None,
    format: Annotated[Format | None, Query(description="csv: the windows as CSV")] = None,
) -> DamageIndexPage | Response:
    """Stored DI windows overlapping [start, end), oldest first, with the baseline used;
    ``format=csv`` or ``Accept: text/csv`` for CSV (``X-Next-Cursor`` when more follow)."""
    check_period(start, end)
    page = views.damage_index_page(session, bridge_id, start, end, cursor, limit)
    if wants_csv(request, format):
        return _windows_csv(bridge_id, page)
    return Response(_windows_json(page), media_type="application/json")


def _windows_json(page: views.WindowPage) -> bytes:
    """The page as `DamageIndexPage` JSON, encoded straight from the service's dataclasses.

    Validating a year of windows into pydantic models only to encode them again was most
    of the request's CPU (bench_damage_index); the views already hold the schema's field
    names and types, and a test checks this document against the schema's own encoding.
    """
    baseline = page.baseline
    document = {
        "bridge_id": page.bridge_id,
        "baseline": None
        if baseline is None
        else {"id": baseline.id, "name": baseline.name, "vehicle_class": baseline.vehicle_class},
        "min_passages_per_bin": page.min_passages_per_bin,
        "min_dynamic_increment": page.min_dynamic_increment,
        "damage_score_threshold": page.damage_score_threshold,
        "windows": page.windows,
        "next": iso_utc(page.next_start) if page.next_start else None,
    }
    return orjson.dumps(document, option=orjson.OPT_UTC_Z)


def _windows_csv(bridge_id: int, page: views.WindowPage) -> Response:
    groups = sorted({g for w in page.windows for g in (w["di_by_group_percent"] or {})})
    columns = ["window_start", "window_end", "di_percent", *(f"di_{g}_percent" for g in groups)]
    columns += ["n_passages", "n_bins", "n_cells", "coverage", "baseline_id"]
    columns += ["f1_hz", "f1_standard_error_hz", "f1_count", "mean_temperature_c"]
    columns += ["di_noise_floor_percent", "damage_score", "damage_score_p_value", "damage_score_threshold"]
    rows = [
        [
            w["window_start"],
            w["window_end"],
            w["di_percent"],
            *((w["di_by_group_percent"] or {}).get(g) for g in groups),
            w["n_passages"],
            w["n_bins"],
            w["n_cells"],
            w["coverage"],
            w["baseline_id"],
            w["f1_hz"],
            w["f1_standard_error_hz"],
            w["f1_count"],
            w["mean_temperature_c"],
            w["di_noise_floor_percent"],
            w["damage_score"],
            w["damage_score_p_value"],
            page.damage_score_threshold,
        ]
        for w in page.windows
    ]
    headers = {"X-Next-Cursor": iso_utc(page.next_start)} if page.next_start else None
    return csv_response(columns, rows, f"bridge-{bridge_id}-damage-index.csv", headers)


@router.get("/daf-pattern", response_model=DafPattern, responses={404: {}, 422: {}})
def daf_pattern(
    bridge_id: BridgeId,
    session: ReadSessionDep,
    start: Start = None,
    end: End = None,
    vehicle_class: Annotated[VehicleClass | None, Query()] = None,
) -> DafPattern:
    """Mean DAF and count per sensor and velocity bin over [start, end), beside the baseline."""
    check_period(start, end)
    bridge = require_bridge(session, bridge_id)
    return DafPattern.model_validate(
        views.daf_pattern(session, bridge, start, end, vehicle_class), from_attributes=True
    )
