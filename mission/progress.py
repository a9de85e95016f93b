"""Progress reports from long computations, delivered through a callback (mission never prints)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class Progress:
    """One step of a long computation: `stage` names it ("bcd", "pso", ...), `step` of `total`.

    A stage's counter runs from 0 (or 1) up, and its last report either has step == total or
    says in `stopped` why it ended early ("converged", ...): a reader never sees a counter that
    simply goes quiet. A stage may run more than once (a second start, a repair); each run
    counts from the start again."""

    stage: str
    step: int
    total: int
    message: str
    stopped: str = ""

    @property
    def final(self) -> bool:
        """Whether this is the last report of the stage's run."""
        return self.step >= self.total or bool(self.stopped)


ProgressCallback = Callable[[Progress], None]


def no_progress(_: Progress) -> None:
    """The default callback: report nothing."""
