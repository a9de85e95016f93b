"""Progress reports from long computations, delivered through a callback (mission never prints)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class Progress:
    """One step of a long computation: `stage` names it ("bcd", "pso", ...), `step` of `total`."""

    stage: str
    step: int
    total: int
    message: str


ProgressCallback = Callable[[Progress], None]


def no_progress(_: Progress) -> None:
    """The default callback: report nothing."""
