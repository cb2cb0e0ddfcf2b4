"""Pydantic models of the library routes (:mod:`app.api.library_routes`)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from app.api.schema_types import TargetIndex


class LibrarySave(BaseModel):
    model_config = ConfigDict(extra="forbid")
    target: TargetIndex | None = Field(None, description="target whose CMP is saved; default the active one")


class LibraryLoad(BaseModel):
    model_config = ConfigDict(extra="forbid")
    target: TargetIndex | None = Field(None, description="target that receives the CMP; default the active one")


class LibraryEntry(BaseModel):
    name: str
    saved_at: float = Field(..., description="[s] since the epoch")
    size_bytes: int


class LibraryList(BaseModel):
    folder: str = Field(..., description="the JSON library folder of older labs, imported into the database once")
    database: str = Field(..., description="the CMP database that holds the library (its named rows)")
    entries: list[LibraryEntry]
