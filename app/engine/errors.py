"""How the engine says that a command could not be applied: the lab stopped, or failed."""

from __future__ import annotations

from cmp.errors import CMPError


class EngineStopped(RuntimeError):
    """The engine thread is not running: commands cannot be applied."""


class EngineFault(RuntimeError):
    """The engine failed while applying a command or learning (a bug, not invalid input); the
    state says ``status: "error"`` with the same message until Start or Reset."""


VALIDATION_ERRORS = (ValueError, CMPError)  # a command's invalid input: the caller's 422
