"""Benchmark runner: ``python -m benchmarks [--json] [--quick] [--write-docs] [NAME ...]``.

Discovers every ``benchmarks/bench_<name>.py``; each has ``run(quick: bool = False) -> dict`` that
returns ``{"NAME": {"value": .., "unit": "..", "peer": "..", "ratio": ..}, ...}`` (a module may
return several entries; extra keys are kept).  Peers are measured in the same run, so the ratio is
the verdict and the absolute value only context.  ``NAME`` selects modules (``log_read`` runs
``bench_log_read.py``) or entries by name.  Without ``--json`` a table goes to stdout; with it one
JSON document.  Progress goes to stderr.  ``--write-docs`` also puts the measured rows into the
table between the ``bench:begin``/``bench:end`` markers of ``docs/reference/performance.md``
(rows of benchmarks not run are kept).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import pkgutil
import sys
import time
import traceback
from pathlib import Path


def discover() -> list[str]:
    """Names of the benchmark modules (``bench_`` prefix removed), sorted."""
    here = Path(__file__).resolve().parent
    return sorted(m.name.removeprefix("bench_") for m in pkgutil.iter_modules([str(here)])
                  if m.name.startswith("bench_"))


def _fmt(x) -> str:
    if isinstance(x, float):
        if not math.isfinite(x):
            return str(x)
        return f"{x:.4g}"
    return "" if x is None else str(x)


def table(results: dict) -> str:
    rows = [("benchmark", "value", "unit", "peer", "ratio")]
    for name, r in results.items():
        rows.append((name, _fmt(r.get("value")), str(r.get("unit", "")), str(r.get("peer", "")),
                     _fmt(r.get("ratio"))))
    widths = [max(len(row[i]) for row in rows) for i in range(5)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


PERF_PAGE = Path(__file__).resolve().parent.parent / "docs" / "reference" / "performance.md"
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def update_page(text: str, results: dict, when: str) -> str:
    """`text` with the rows of `results` replacing (or added to) the table between the markers."""
    if BEGIN not in text or END not in text:
        raise ValueError(f"no {BEGIN} ... {END} block in the performance page")
    head, rest = text.split(BEGIN, 1)
    old, tail = rest.split(END, 1)
    rows = {ln.split("|")[1].strip(" `"): ln for ln in old.splitlines()
            if ln.startswith("| `")}
    for name, r in results.items():
        cells = [f"`{name}`", _fmt(r.get("value")), str(r.get("unit", "")),
                 str(r.get("peer", "")).replace("|", "/"), _fmt(r.get("ratio")), when]
        rows[name] = "| " + " | ".join(cells) + " |"
    table = ["| benchmark | value | unit | peer | ratio | measured |", "|---|---|---|---|---|---|",
             *(rows[k] for k in sorted(rows))]
    return head + BEGIN + "\n" + "\n".join(table) + "\n" + END + tail


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run (default: all)")
    ap.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    ap.add_argument("--quick", action="store_true", help="smaller problem sizes (smoke test)")
    ap.add_argument("--list", action="store_true", help="list the benchmark modules and exit")
    ap.add_argument("--write-docs", action="store_true",
                    help=f"update the measured table in {PERF_PAGE.name} (docs/reference/)")
    args = ap.parse_args(argv)
    mods = discover()
    if args.list:
        print("\n".join(mods))
        return 0
    wanted = set(args.names)
    selected = [m for m in mods if not wanted or m in wanted or any(w.startswith(m) for w in wanted)]
    unknown = [w for w in wanted if not any(w == m or w.startswith(m) for m in mods)]
    if unknown:
        print(f"benchmarks: error: unknown benchmark {unknown[0]!r} (have: {', '.join(mods)})",
              file=sys.stderr)
        return 2
    results: dict = {}
    failed = 0
    for m in selected:
        t0 = time.perf_counter()
        print(f"benchmarks: running {m} ...", file=sys.stderr, flush=True)
        try:
            mod = importlib.import_module(f"benchmarks.bench_{m}")
            out = mod.run(quick=args.quick)
        except Exception as e:  # noqa: BLE001 - report and go on with the others
            failed += 1
            print(f"benchmarks: {m} failed: {type(e).__name__}: {e}", file=sys.stderr)
            traceback.print_exc(file=sys.stderr)
            continue
        for name, r in out.items():
            if wanted and m not in wanted and name not in wanted:
                continue
            results[name] = r
        print(f"benchmarks: {m} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    if args.json:
        json.dump(results, sys.stdout, indent=1, default=float)
        sys.stdout.write("\n")
    else:
        print(table(results))
    if args.write_docs and results and not args.quick:
        when = time.strftime("%Y-%m-%d", time.gmtime()) + f", {os.cpu_count()} cores"
        PERF_PAGE.write_text(update_page(PERF_PAGE.read_text(), results, when))
        print(f"benchmarks: updated {PERF_PAGE}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
