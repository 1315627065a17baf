"""Routes for the damage index per window and the DAF-velocity pattern."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query

from app.api.bridges import BridgeId
from app.api.deps import SessionDep
from app.api.schemas.baselines import VehicleClass
from app.api.schemas.common import UtcDatetime
from app.api.schemas.damage import DafPattern, DamageIndexPage
from app.db.repositories.windows import windows_between
from app.errors import InvalidInput, field_error
from app.services import views
from app.services.bridges import require_bridge

router = APIRouter(prefix="/v1/bridges/{bridge_id}", tags=["damage index"])

MAX_WINDOWS_PAGE = 2000

Start = Annotated[UtcDatetime | None, Query(description="ISO 8601 with a zone; inclusive.")]
End = Annotated[UtcDatetime | None, Query(description="ISO 8601 with a zone; exclusive.")]


def _check_period(start: datetime | None, end: datetime | None) -> None:
    if start is not None and end is not None and not start < end:
        raise InvalidInput("start must be before end.",
                           errors=[field_error(["query", "end"], "end must be after start", "period_order")])


@router.get("/damage-index", response_model=DamageIndexPage, responses={404: {}, 422: {}})
def damage_index(
    bridge_id: BridgeId,
    session: SessionDep,
    start: Start = None,
    end: End = None,
    limit: Annotated[int, Query(ge=1, le=MAX_WINDOWS_PAGE)] = 400,
    cursor: Annotated[UtcDatetime | None, Query(description="`next` of the previous page.")] = None,
) -> DamageIndexPage:
    """Stored DI windows overlapping [start, end), oldest first, with the baseline used."""
    _check_period(start, end)
    bridge = require_bridge(session, bridge_id)
    if cursor is None:
        rows = windows_between(session, bridge_id, start, end, limit + 1)
    else:  # a cursor is the start of the first window not yet returned
        first = cursor if start is None else max(cursor, start)
        rows = windows_between(session, bridge_id, first, end, limit + 1, from_start=True)
    page = rows[:limit]
    return DamageIndexPage(
        bridge_id=bridge_id,
        baseline=views.baseline_ref(session, bridge.active_baseline_id),
        min_passages_per_bin=bridge.min_passages_per_bin,
        min_dynamic_increment=bridge.min_dynamic_increment,
        windows=[views.window_read(w) for w in page],
        next=rows[limit].window_start.isoformat().replace("+00:00", "Z") if len(rows) > limit else None,
    )


@router.get("/daf-pattern", response_model=DafPattern, responses={404: {}, 422: {}})
def daf_pattern(
    bridge_id: BridgeId,
    session: SessionDep,
    start: Start = None,
    end: End = None,
    vehicle_class: Annotated[VehicleClass | None, Query()] = None,
) -> DafPattern:
    """Mean DAF and count per sensor and velocity bin over [start, end), beside the baseline."""
    _check_period(start, end)
    bridge = require_bridge(session, bridge_id)
    return views.daf_pattern(session, bridge, start, end, vehicle_class)
