"""Routes for bridges (placeholder until filled in)."""

from __future__ import annotations

from fastapi import APIRouter

router = APIRouter(tags=["bridges"])
