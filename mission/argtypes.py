"""argparse `type=` converters for numbers with a range, shared by the `gcs` and `sitl-mock`
command lines (both may import mission; neither may import the other's CLI)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def number_arg(
    kind: type[float] | type[int] = float,
    *,
    what: str = "a number",
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
    allow_inf: bool = False,
) -> Callable[[str], float]:
    """A converter that parses `kind` and checks the bounds, failing with one line that names
    what was expected ("expected seconds > 0, got -1"). NaN is always refused; +inf only with
    allow_inf (meaning "no limit")."""
    if ge is not None and le is not None:
        bound = f"in [{ge:g}, {le:g}]"
    else:
        bound = " and ".join(f"{op} {v:g}" for op, v in ((">", gt), (">=", ge), ("<=", le)) if v is not None)

    def convert(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        ok = not math.isnan(value) and (allow_inf and value == math.inf or math.isfinite(value))
        ok = ok and (gt is None or value > gt) and (ge is None or value >= ge) and (le is None or value <= le)
        if not ok:
            raise argparse.ArgumentTypeError(f"expected {what} {bound}".rstrip() + f", got {text}")
        return value

    return convert
