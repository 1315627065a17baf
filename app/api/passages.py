"""Routes for passages: ingestion (one or a batch), one passage, a bridge's passages."""

from __future__ import annotations

import asyncio
import functools
from collections.abc import Callable, Coroutine
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from fastapi.routing import APIRoute
from sqlalchemy.orm import Session, sessionmaker

from app.api.access import PrincipalDep, authorize
from app.api.deps import (
    BridgeId,
    PassageId,
    ReadSessionDep,
    SensorCodeCacheDep,
    SettingsDep,
    WriteSessionDep,
    get_sensor_code_cache,
)
from app.api.problems import error_document
from app.api.schemas.bridges import MAX_SENSORS
from app.api.schemas.common import (
    MAX_ID_32,
    Page,
    UtcDatetime,
    check_period,
    decode_cursor,
    inline_json_schema,
    json_request_body,
    validate_object,
)
from app.api.schemas.json_body import BatchJsonBody, PassageJsonBody, read_passage_json_body
from app.api.schemas.passages import (
    BatchIn,
    BatchItemResult,
    BatchResult,
    PassageIn,
    PassageRead,
    PassageStatus,
    base64_samples_bound,
    passage_read,
    validate_passage,
)
from app.api.urls import passage_url
from app.config import Settings
from app.db.engine import engine_of, unit_of_work
from app.errors import InvalidInput, NotFound, ProblemError, field_error
from app.services import ingestion, passages
from app.services.ingestion import AsyncPassageWriter, IngestOutcome, SensorCodeCache
from app.services.passage_input import PassageInput

router = APIRouter(tags=["passages"])

MAX_PASSAGE_PAGE = 500

_INGEST_DOC = json_request_body(inline_json_schema(PassageIn))
_BATCH_DOC = json_request_body(
    {
        "type": "object",
        "additionalProperties": False,
        "required": ["passages"],
        "properties": {
            "passages": {
                "type": "array",
                "minItems": 1,
                # Each item is validated alone: one that is not a passage (not even an object)
                # fails alone, with its 422 problem in its result, and the batch answers 200.
                "items": {
                    "description": "A passage, as the single endpoint's body; anything else fails alone.",
                    "anyOf": [inline_json_schema(PassageIn), {}],
                },
            }
        },
    }
)


def check_trace_sizes(body: object, max_samples: int) -> None:
    """`InvalidInput` for too many traces or samples, by ``len()`` on the parsed body.

    Runs before the model: pydantic would validate (and copy) every sample of an oversized
    trace before any limit could refuse it (one 16 MiB passage cost 12 s of CPU that way).
    """
    if not isinstance(body, dict):
        return
    strain = body.get("strain_microstrain")
    if not isinstance(strain, dict):
        return
    loc = ["body", "strain_microstrain"]
    if len(strain) > MAX_SENSORS:
        raise InvalidInput(
            f"{len(strain)} traces, over the limit of {MAX_SENSORS} sensors.",
            errors=[field_error(loc, f"at most {MAX_SENSORS} traces", "too_many_sensors")],
        )
    sizes = {code: _samples_bound(series) for code, series in strain.items()}
    errors = [
        field_error(
            [*loc, str(code)[:64]],
            f"{size} samples, over the limit of {max_samples}",
            "too_many_samples",
        )
        for code, size in sizes.items()
        if size > max_samples
    ]
    if errors:
        raise InvalidInput(
            f"{len(errors)} trace(s) over the limit of {max_samples} samples; see 'errors'.",
            errors=errors[:50],
        )


def _samples_bound(series: object) -> int:
    # A list or an array by its length; a base64 trace by what its characters can hold.
    if isinstance(series, list | np.ndarray):
        return len(series)
    return base64_samples_bound(series) if isinstance(series, str) else 0


def _small_enough_for_the_loop(body: object, settings: Settings) -> bool:
    """Whether this passage is small enough to validate and store on the event loop, where the
    app started an event-loop writer (PostgreSQL, `SHM_INGEST_ON_EVENT_LOOP_MAX_SAMPLES` not 0:
    `app.main.event_loop_writer` decides).

    Its work (a few ms of CPU, and one insert, awaited) costs less than handing it to a worker
    thread and back: with the hop, and the GIL passing between the loop and the thread at every
    release (numpy, zstd, the socket), a passage took 1.16 to 1.3 times the server CPU in JSON
    and 1.12 to 1.35 times in the compact encoding on a thread (`bench/bench_ingest.py
    --event-loop-ab`, two runs of three alternating rounds each, two API processes, 16
    connections, with the insert then blocking the loop).
    The loop is busy for the checks and the encoding, as it already is while parsing the body; a
    large passage, or SQLite (whose write lock may be held by the worker for a while), takes the
    thread.
    """
    strain = body.get("strain_microstrain") if isinstance(body, dict) else None
    if not isinstance(strain, dict):
        return False  # refused by validation: the thread, as any other refusal
    return sum(map(_samples_bound, strain.values())) <= settings.ingest_on_event_loop_max_samples


def _validated_passage(body: object, settings: Settings) -> PassageInput:
    check_trace_sizes(body, settings.max_samples_per_trace)
    return validate_passage(body)


def _ingest_and_commit(
    factory: sessionmaker[Session], bridge_id: int, body: object, settings: Settings, cache: SensorCodeCache
) -> tuple[IngestOutcome, PassageRead]:
    # Validation, the inserts and one transaction, committed before this returns, so before
    # the response is sent: without a session in the common case, else in a unit of work.
    passage = _validated_passage(body, settings)
    outcome = ingestion.ingest_new_passage(engine_of(factory), bridge_id, passage, settings, cache)
    if outcome is not None:
        return outcome, passage_read(passages.new_passage_view(outcome.passage))
    return _commit_in_session(factory, bridge_id, passage, settings, cache)


def _commit_in_session(
    factory: sessionmaker[Session],
    bridge_id: int,
    passage: PassageInput,
    settings: Settings,
    cache: SensorCodeCache,
) -> tuple[IngestOutcome, PassageRead]:
    with unit_of_work(factory) as session:
        outcome = ingestion.ingest_passage(session, bridge_id, passage, settings, cache)
        view = passages.views_of(session, [outcome.passage], [outcome.created])[0]
    return outcome, passage_read(view)


async def _ingest_on_event_loop(
    state: Any, writer: AsyncPassageWriter, bridge_id: int, body: object, cache: SensorCodeCache
) -> tuple[IngestOutcome, PassageRead]:
    """`_ingest_and_commit` on the loop, the common case's insert awaited (`writer`): the loop
    parses and checks other passages meanwhile."""
    passage = _validated_passage(body, state.settings)
    outcome = await ingestion.ingest_new_passage_async(writer, bridge_id, passage, state.settings, cache)
    if outcome is not None:
        return outcome, passage_read(passages.new_passage_view(outcome.passage))
    return _commit_in_session(state.session_factory, bridge_id, passage, state.settings, cache)


class _IngestRoute(APIRoute):
    """The ingestion route, with its dependencies run directly in the common case.

    FastAPI's dependency resolution (a pass over the route's dependant tree, building the
    path, query, header and cookie values and their errors, each time) cost more than
    validating the passage's scalar fields. Here, when the ``bridge_id`` is plainly a valid
    one (ASCII digits within `BridgeId`'s bounds), the route's dependencies run in FastAPI's
    order, called directly: the app's `authorize`, then the body (`read_passage_json_body`),
    then the endpoint's work; their errors are the same exceptions, answered by the same
    handlers. Anything else (an id FastAPI would refuse or must coerce) takes FastAPI's own
    handler, so its answers are FastAPI's.
    """

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        general = super().get_route_handler()

        async def handler(request: Request) -> Response:
            raw_id = request.path_params.get("bridge_id")
            if not (isinstance(raw_id, str) and raw_id.isascii() and raw_id.isdigit()):
                return await general(request)
            bridge_id = int(raw_id)
            if not 1 <= bridge_id <= MAX_ID_32:  # `BridgeId`'s bounds
                return await general(request)
            await authorize(request)
            return await _ingest(request, bridge_id, await read_passage_json_body(request))

        return handler


async def ingest_passage(bridge_id: BridgeId, body: PassageJsonBody, request: Request) -> Response:
    """Accept one passage: 202 once it and its traces are committed, 200 for a retry.

    The hot path: the body is parsed on the event loop; a small passage is then checked and
    encoded there and its insert awaited (`_ingest_on_event_loop`), a large one goes to ONE
    worker-thread call for validation, the insert and the commit. Sync dependencies would each
    cost a thread hop of their own (session open, settings, route, session close).
    """
    return await _ingest(request, bridge_id, body)


async def _ingest(request: Request, bridge_id: int, body: object) -> Response:
    state = request.app.state
    cache = get_sensor_code_cache(request)
    writer: AsyncPassageWriter | None = getattr(state, "passage_writer", None)  # set by the lifespan
    if writer is not None and _small_enough_for_the_loop(body, state.settings):
        outcome, read = await _ingest_on_event_loop(state, writer, bridge_id, body, cache)
    else:
        work = functools.partial(
            _ingest_and_commit, state.session_factory, bridge_id, body, state.settings, cache
        )
        # The loop's executor rather than anyio's thread limiter (run_in_threadpool): the hop skips
        # the limiter's bookkeeping; the concurrency limit already bounds the requests that wait.
        outcome, read = await asyncio.get_running_loop().run_in_executor(None, work)
    return Response(
        read.model_dump_json(),
        status_code=202 if outcome.created else 200,
        media_type="application/json",
        headers={"Location": passage_url(read.id)},
    )


router.add_api_route(
    "/v1/bridges/{bridge_id}/passages",
    ingest_passage,
    methods=["POST"],
    status_code=202,
    response_model=PassageRead,
    responses={200: {"model": PassageRead}, 404: {}, 409: {}, 413: {}, 415: {}, 422: {}},
    openapi_extra=_INGEST_DOC,
    route_class_override=_IngestRoute,
)


def _validated_items(items: list[Any], settings: Settings) -> list[PassageInput | ProblemError]:
    validated: list[PassageInput | ProblemError] = []
    for item in items:
        try:
            validated.append(_validated_passage(item, settings))
        except ProblemError as exc:
            validated.append(exc)
    return validated


@router.post(
    "/v1/bridges/{bridge_id}/passages/batch",
    response_model=BatchResult,
    responses={404: {}, 413: {}, 415: {}, 422: {}},
    openapi_extra=_BATCH_DOC,
)
def ingest_batch(
    bridge_id: BridgeId,
    body: BatchJsonBody,
    session: WriteSessionDep,
    settings: SettingsDep,
    cache: SensorCodeCacheDep,
    request: Request,
) -> BatchResult:
    """Accept up to ``SHM_MAX_BATCH_ITEMS`` passages; a result per item, in order (207-style)."""
    batch = validate_object(BatchIn, body, 'A batch {"passages": [...]}')
    ingestion.check_batch_size(len(batch.passages), settings.max_batch_items)  # before any item
    outcomes = ingestion.ingest_batch(
        session, bridge_id, _validated_items(batch.passages, settings), settings, cache
    )
    stored = [o for o in outcomes if isinstance(o, IngestOutcome)]
    views = iter(passages.views_of(session, [o.passage for o in stored], [o.created for o in stored]))
    results = []
    for index, outcome in enumerate(outcomes):
        if isinstance(outcome, ProblemError):
            results.append(
                BatchItemResult(
                    index=index,
                    status_code=outcome.status,
                    problem=error_document(outcome, request.url.path),
                )
            )
        else:
            results.append(
                BatchItemResult(
                    index=index,
                    status_code=202 if outcome.created else 200,
                    passage=passage_read(next(views)),
                )
            )
    return BatchResult(results=results)


@router.get("/v1/passages/{passage_id}", response_model=PassageRead, responses={404: {}})
def get_passage(passage_id: PassageId, session: ReadSessionDep, principal: PrincipalDep) -> PassageRead:
    view = passages.get_passage(session, passage_id)
    if not principal.sees_bridge(view.passage.bridge_id):
        raise NotFound(f"No passage with id {passage_id}.")  # the same answer as for no passage
    return passage_read(view)


@router.get("/v1/bridges/{bridge_id}/passages", response_model=Page[PassageRead], responses={404: {}})
def list_passages(
    bridge_id: BridgeId,
    session: ReadSessionDep,
    start: Annotated[UtcDatetime | None, Query(description="measured_at >= start")] = None,
    end: Annotated[UtcDatetime | None, Query(description="measured_at < end")] = None,
    status: PassageStatus | None = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PASSAGE_PAGE)] = 100,
    cursor: Annotated[str | None, Query(max_length=64)] = None,
) -> Page[PassageRead]:
    """A bridge's passages (no traces) by id, filtered on measured_at and status."""
    check_period(start, end)
    rows = passages.list_passages(
        session,
        bridge_id,
        start=start,
        end=end,
        status=status,
        after_id=decode_cursor(cursor),
        limit=limit + 1,
    )
    return Page[PassageRead].of(rows, limit, passage_read)
