"""The project's error types. Raised by the cores, caught only at the process shells."""

from __future__ import annotations

__all__ = ["InfeasibleMissionError", "InputError", "UavcovError"]


class UavcovError(Exception):
    """Base class of every error uavcov raises on purpose."""


class InputError(UavcovError):
    """Bad user input: names the source (file), the field and the offending value.

    ``str(err)`` is a one-line message such as
    ``mission.toml: region.outer: polygon is self-intersecting near (1200.0, 340.0)``.
    """

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        super().__init__(f"{source}: {field}: {problem}")


class InfeasibleMissionError(UavcovError):
    """The fleet cannot fly the mission (endurance, coverage); the message gives the numbers."""
