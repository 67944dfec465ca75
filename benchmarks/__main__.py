"""Run the benchmark suite and print one table (see ``benchmarks/__init__.py``)."""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

from benchmarks import BENCHMARKS
from benchmarks.common import DATA_DIR, Settings
from benchmarks.harness import Row, format_table, write_results
from lonplan.errors import MapWarning, SceneWarning

RESULTS = Path(__file__).resolve().parent / "results" / "latest.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a smoke-sized run (~1 min)")
    parser.add_argument(
        "--only", choices=sorted(BENCHMARKS), action="append", help="run only this benchmark"
    )
    parser.add_argument("--data", type=Path, default=DATA_DIR, help="folder of real sources")
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON results file")
    args = parser.parse_args(argv)
    settings = Settings.make(args.quick, args.data)
    names = args.only or list(BENCHMARKS)
    rows: list[Row] = []
    log: list[str] = []
    start = time.perf_counter()
    with warnings.catch_warnings():
        # The fixtures' maps have dangling references and some actors are off the map:
        # expected, and not what is measured.
        warnings.simplefilter("ignore", MapWarning)
        warnings.simplefilter("ignore", SceneWarning)
        for name in names:
            t0 = time.perf_counter()
            new = BENCHMARKS[name](settings, log)
            rows.extend(new)
            print(f"{name}: {len(new)} cases in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    elapsed = time.perf_counter() - start
    print(format_table(rows))
    for line in log:
        print(line)
    mode = "quick" if args.quick else "full"
    print(f"({mode} run, {elapsed:.0f} s; ratio = reference / lonplan, i.e. lonplan's speed-up)")
    write_results(
        rows,
        args.out,
        {
            "quick": args.quick,
            "only": names,
            "data_dir": str(args.data),
            "elapsed_s": elapsed,
            "skipped": log,
        },
    )
    print(f"results: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
