"""Dashboard pages: server-rendered HTML (Jinja2), plots drawn by the app's own plotly.min.js.

Every figure on a page is also a table or a sentence, so that the essentials read with
JavaScript off. Pages read through app/services, like the API; no SQL here.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query, Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates
from jinja2 import pass_context
from sqlalchemy.orm import Session

from app.db.engine import unit_of_work
from app.errors import NotFound
from app.services import dashboard
from app.web import plots

router = APIRouter(include_in_schema=False)


def _read_session(request: Request) -> Iterator[Session]:
    # app.web sits beside app.api (the layer contract keeps them apart), so it has its own
    # copy of the API's read dependency: a read-only unit of work (on SQLite no write lock).
    with unit_of_work(request.app.state.session_factory, read_only=True) as session:
        yield session


ReadSessionDep = Annotated[Session, Depends(_read_session)]
BridgeId = Annotated[int, Path(ge=1, le=2**31 - 1)]
BaselineId = Annotated[int, Path(ge=1, le=2**31 - 1)]
PassageId = Annotated[int, Path(ge=1, le=2**63 - 1)]

TEMPLATES_DIR = FilePath(__file__).parent / "templates"
templates = Jinja2Templates(directory=TEMPLATES_DIR)


def _utc(moment: datetime | None) -> str:
    if moment is None:
        return "—"
    return moment.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def _num(value: float | None, digits: int = 2, unit: str = "") -> str:
    if value is None or not math.isfinite(value):
        return "—"
    return f"{value:.{digits}f}{unit}"


def _pct(fraction: float | None) -> str:
    return "—" if fraction is None else f"{100 * fraction:.0f} %"


def _input_value(moment: datetime | None) -> str:
    """For <input type="datetime-local">, which has no zone: the page says the values are UTC."""
    return "" if moment is None else moment.astimezone(UTC).strftime("%Y-%m-%dT%H:%M")


@pass_context
def _link(context: dict[str, Any], name: str, **params: Any) -> str:
    """A root-relative URL of a route or a static file (no host: pages work behind any proxy)."""
    request: Request = context["request"]
    return request.scope.get("root_path", "") + str(request.app.url_path_for(name, **params))


templates.env.globals["link"] = _link
templates.env.filters["utc"] = _utc
templates.env.filters["num"] = _num
templates.env.filters["pct"] = _pct
templates.env.filters["input_value"] = _input_value


def _clean(value: Any) -> Any:
    """NaN and infinities become null (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def _figure_json(figure: dict[str, Any]) -> str:
    # Inside <script type="application/json">: "</" must not end the element early.
    return json.dumps(_clean(figure), separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def _render(request: Request, name: str, status_code: int = 200, **context: Any) -> HTMLResponse:
    return templates.TemplateResponse(request, name, context, status_code=status_code)


def _not_found(request: Request, exc: NotFound) -> HTMLResponse:
    return _render(request, "not_found.html", status_code=404, message=exc.detail)


def _parse_time(value: str | None) -> datetime | None:
    """A form's datetime-local (no zone: taken as UTC) or an ISO 8601 time with a zone."""
    if not value:
        return None
    try:
        moment = datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        return None
    return moment.replace(tzinfo=UTC) if moment.tzinfo is None else moment.astimezone(UTC)


@router.get("/", response_class=HTMLResponse)
def bridges_page(request: Request, session: ReadSessionDep) -> HTMLResponse:
    return _render(request, "bridges.html", rows=dashboard.bridges_overview(session), now=datetime.now(UTC))


@router.get("/bridges/{bridge_id}", response_class=HTMLResponse)
def bridge_page(
    request: Request,
    bridge_id: BridgeId,
    session: ReadSessionDep,
    range: Annotated[str, Query(max_length=16)] = dashboard.DEFAULT_RANGE,
    start: Annotated[str | None, Query(max_length=40)] = None,
    end: Annotated[str | None, Query(max_length=40)] = None,
) -> HTMLResponse:
    try:
        page = dashboard.bridge_page(
            session, bridge_id, range_key=range, start=_parse_time(start), end=_parse_time(end)
        )
    except NotFound as exc:
        return _not_found(request, exc)
    trend = plots.trend_figure(
        page.windows,
        page.groups,
        threshold_percent=page.overview.di_threshold_percent,
        noise_floor_percent=page.noise_floor_percent,
        score_threshold=page.overview.score_threshold,
        alert_events=page.alert_markers,
        rule_names=page.rule_names,
    )
    return _render(
        request,
        "bridge.html",
        page=page,
        bridge=page.overview.bridge,
        ranges=list(dashboard.RANGES),
        trend_json=_figure_json(trend),
        pattern_json=_figure_json(plots.pattern_figure(page.pattern_by_group)),
        recent_windows=list(reversed(page.windows[-12:])),
    )


@router.get("/passages/{passage_id}", response_class=HTMLResponse)
def passage_page(request: Request, passage_id: PassageId, session: ReadSessionDep) -> HTMLResponse:
    try:
        page = dashboard.passage_page(session, passage_id)
    except NotFound as exc:
        return _not_found(request, exc)
    return _render(
        request,
        "passage.html",
        page=page,
        passage=page.view.passage,
        bridge=page.bridge,
        figure_json=_figure_json(plots.passage_figure(page)) if page.traces else None,
    )


@router.get("/bridges/{bridge_id}/baselines/{baseline_id}", response_class=HTMLResponse)
def baseline_page(
    request: Request, bridge_id: BridgeId, baseline_id: BaselineId, session: ReadSessionDep
) -> HTMLResponse:
    try:
        bridge, detail = dashboard.baseline_page(session, bridge_id, baseline_id)
    except NotFound as exc:
        return _not_found(request, exc)
    return _render(
        request,
        "baseline.html",
        bridge=bridge,
        baseline=detail,
        figure_json=_figure_json(plots.baseline_figure(detail)),
    )
