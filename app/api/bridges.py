"""Routes for bridges: register one with its sensors, list them, show one."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from app.api.access import PrincipalDep
from app.api.deps import BridgeId, ReadSessionDep, SettingsDep, WriteSessionDep
from app.api.schemas.bridges import BridgeCreate, BridgeRead, bridge_read
from app.api.schemas.common import Page, decode_cursor, inline_json_schema, json_request_body, validate_object
from app.api.schemas.json_body import JsonBody
from app.api.urls import bridge_url
from app.db.models import Bridge
from app.services import bridges as service

router = APIRouter(prefix="/v1/bridges", tags=["bridges"])

MAX_BRIDGE_PAGE = 200


@router.post(
    "",
    status_code=201,
    response_model=BridgeRead,
    responses={200: {}, 409: {}, 415: {}, 422: {}},
    openapi_extra=json_request_body(inline_json_schema(BridgeCreate)),
)
def create_bridge(body: JsonBody, session: WriteSessionDep, settings: SettingsDep) -> JSONResponse:
    """Register a bridge and its sensors (201 with a Location). The same registration again
    answers 200 with the stored bridge; a different one under a taken name 409."""
    bridge, created = service.create_bridge(
        session, validate_object(BridgeCreate, body, "A bridge"), settings
    )
    return JSONResponse(
        _read(session, bridge).model_dump(mode="json"),
        status_code=201 if created else 200,
        headers={"Location": bridge_url(bridge.id)},
    )


@router.get("", response_model=Page[BridgeRead])
def list_bridges(
    session: ReadSessionDep,
    principal: PrincipalDep,
    limit: Annotated[int, Query(ge=1, le=MAX_BRIDGE_PAGE)] = 50,
    cursor: Annotated[str | None, Query(max_length=64)] = None,
) -> Page[BridgeRead]:
    """Bridges by id, ``limit`` per page (at most 200); follow ``next`` for the rest."""
    rows = service.list_bridges(
        session, after_id=decode_cursor(cursor), limit=limit + 1, only_ids=principal.bridge_ids
    )
    # One indexed query per bridge listed (at most MAX_BRIDGE_PAGE) for its measured f1, or
    # for its start-up estimate while it has none.
    return Page[BridgeRead].of(rows, limit, lambda b: _read(session, b))


@router.get("/{bridge_id}", response_model=BridgeRead, responses={404: {}})
def get_bridge(bridge_id: BridgeId, session: ReadSessionDep) -> BridgeRead:
    """A bridge with the f1 in use (registered or estimated, and since when), its start-up
    estimate when registered without f1_hz, and the f1 its latest passages measure."""
    return _read(session, service.require_bridge(session, bridge_id))


def _read(session: Session, bridge: Bridge) -> BridgeRead:
    return bridge_read(bridge, service.measured_f1(session, bridge), service.f1_estimation(session, bridge))
