"""A small timing harness: warm-up, repeats, median and interquartile range, one table, JSON.

Times are wall-clock (``time.perf_counter``) of a whole callable; a row divides them by its
number of items (scenes, actor-frames) so that the unit reads "ms per item". The speed-up
(``ratio``) is reference median / lonplan median: above 1, lonplan is faster.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from lonplan.io.atomic import write_text_atomic


@dataclass(frozen=True)
class Timing:
    """Repeated wall-clock times of one callable, in seconds.

    Attributes:
        samples_s: (R,) time of each timed repeat (warm-up runs excluded).
        warmup: number of untimed warm-up runs before them.
    """

    samples_s: tuple[float, ...]
    warmup: int

    def __post_init__(self) -> None:
        if not self.samples_s:
            raise ValueError("Timing.samples_s is empty: at least one timed repeat is needed")

    @property
    def median_s(self) -> float:
        """Median of the samples."""
        return statistics.median(self.samples_s)

    @property
    def quartiles_s(self) -> tuple[float, float]:
        """25th and 75th percentiles (inclusive method; both the median for one sample)."""
        if len(self.samples_s) < 2:
            return self.samples_s[0], self.samples_s[0]
        q = statistics.quantiles(self.samples_s, n=4, method="inclusive")
        return q[0], q[2]

    @property
    def iqr_s(self) -> float:
        """Interquartile range of the samples."""
        lo, hi = self.quartiles_s
        return hi - lo


@dataclass(frozen=True)
class Budget:
    """How long to measure: warm-up runs, repeats, and a time cap per measurement.

    Attributes:
        warmup: untimed runs first.
        repeats: timed runs wanted.
        min_repeats: timed runs always made, even past ``max_total_s``.
        max_total_s: stop repeating once the timed runs took this long (and
            ``min_repeats`` are done).
    """

    warmup: int = 1
    repeats: int = 5
    min_repeats: int = 3
    max_total_s: float = 30.0


def measure(fn: Callable[[], Any], budget: Budget) -> tuple[Timing, Any]:
    """Time ``fn`` under ``budget``; returns the timing and the last run's result."""
    result: Any = None
    for _ in range(budget.warmup):
        result = fn()
    samples: list[float] = []
    while len(samples) < max(1, budget.repeats):
        start = time.perf_counter()
        result = fn()
        samples.append(time.perf_counter() - start)
        if len(samples) >= budget.min_repeats and sum(samples) >= budget.max_total_s:
            break
    return Timing(tuple(samples), budget.warmup), result


@dataclass(frozen=True)
class Row:
    """One line of the table: a benchmark on one case, lonplan against the reference.

    Attributes:
        benchmark: benchmark name (what ``--only`` selects).
        case: what it ran on (a source).
        unit: unit of the per-item times, e.g. ``"ms / scene"``.
        items: the number of items one run handles; times are divided by it.
        scale: seconds -> unit (1000 for ms).
        lonplan: lonplan's timing of one run.
        reference: the reference's timing of one run (None where there is none).
        check: what was checked to agree between the two outputs.
        notes: anything else worth keeping with the numbers.
    """

    benchmark: str
    case: str
    unit: str
    items: int
    scale: float
    lonplan: Timing
    reference: Timing | None
    check: str = ""
    notes: dict[str, Any] = field(default_factory=dict)

    def per_item(self, seconds: float) -> float:
        """A run's time in this row's unit per item."""
        return seconds * self.scale / max(1, self.items)

    @property
    def ratio(self) -> float | None:
        """Speed-up: reference median / lonplan median."""
        if self.reference is None or self.lonplan.median_s <= 0:
            return None
        return self.reference.median_s / self.lonplan.median_s

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict with per-item medians and IQRs as well as the raw samples."""

        def timing(t: Timing | None) -> dict[str, Any] | None:
            if t is None:
                return None
            lo, hi = t.quartiles_s
            return {
                "median": self.per_item(t.median_s),
                "q25": self.per_item(lo),
                "q75": self.per_item(hi),
                "iqr": self.per_item(t.iqr_s),
                "samples_s": list(t.samples_s),
                "warmup": t.warmup,
            }

        return {
            "benchmark": self.benchmark,
            "case": self.case,
            "unit": self.unit,
            "items": self.items,
            "lonplan": timing(self.lonplan),
            "reference": timing(self.reference),
            "ratio": self.ratio,
            "check": self.check,
            "notes": self.notes,
        }


def _cell(row: Row, timing: Timing | None) -> str:
    if timing is None:
        return "-"
    return f"{_num(row.per_item(timing.median_s))} (IQR {_num(row.per_item(timing.iqr_s))})"


def _num(value: float) -> str:
    if value >= 100:
        return f"{value:.0f}"
    if value >= 10:
        return f"{value:.1f}"
    return f"{value:.2f}"


def format_table(rows: Sequence[Row]) -> str:
    """One plain-text table: benchmark, unit, lonplan and reference medians, ratio."""
    header = ("benchmark", "unit", "lonplan (median)", "reference (median)", "ratio")
    body = [
        (
            f"{r.benchmark}[{r.case}]",
            r.unit,
            _cell(r, r.lonplan),
            _cell(r, r.reference),
            "-" if r.ratio is None else f"{r.ratio:.1f}x",
        )
        for r in rows
    ]
    widths = [max(len(line[i]) for line in (header, *body)) for i in range(len(header))]

    def fmt(line: Sequence[str]) -> str:
        left = [line[i].ljust(widths[i]) for i in range(2)]
        right = [line[i].rjust(widths[i]) for i in range(2, len(line))]
        return "  ".join(left + right)

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([fmt(header), rule, *(fmt(line) for line in body)])


def environment() -> dict[str, Any]:
    """Where the numbers were measured: Python, library versions, CPU count."""
    import matplotlib
    import numpy
    import pyarrow
    import shapely

    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "numpy": numpy.__version__,
        "shapely": shapely.__version__,
        "pyarrow": pyarrow.__version__,
        "matplotlib": matplotlib.__version__,
    }


def write_results(rows: Sequence[Row], path: Path, settings: dict[str, Any]) -> None:
    """Write every row, the settings and the environment as JSON, atomically."""
    data = {
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "settings": settings,
        "environment": environment(),
        "results": [r.to_json() for r in rows],
    }
    write_text_atomic(path, json.dumps(data, indent=2) + "\n")


__all__ = ["Budget", "Row", "Timing", "format_table", "measure", "write_results"]
