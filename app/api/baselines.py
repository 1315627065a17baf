"""Routes for baselines (placeholder until filled in)."""

from __future__ import annotations

from fastapi import APIRouter

router = APIRouter(tags=["baselines"])
