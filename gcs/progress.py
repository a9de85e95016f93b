"""Progress lines on stderr: one line per report, so logs and terminals both read well."""

from __future__ import annotations

import sys
from typing import TextIO

from mission.progress import Progress


class StderrProgress:
    """A ProgressCallback that writes `[stage step/total] message` lines to a stream."""

    def __init__(self, stream: TextIO | None = None, *, quiet: bool = False) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet

    def __call__(self, p: Progress) -> None:
        if not self.quiet:
            stopped = f"{p.stopped}; " if p.stopped else ""
            print(f"[{p.stage} {p.step}/{p.total}] {stopped}{p.message}", file=self.stream, flush=True)
