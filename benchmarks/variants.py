"""Compare variants of a model from sweep CSVs: Rs per paper scene and differences.

    python benchmarks/variants.py ours=results/sweep.csv:ours \\
        navjax=results/sweep.csv:navjax first=results/ablations/navjax/product-3m/sweep.csv

Each entry is LABEL=CSV[:MODEL]: the rows of CSV (written by ``benchmarks/sweep.py``)
whose model is MODEL (all rows if omitted, which must then hold one model). Prints
the Rs of every entry on the ten paper scenes (seeds pooled) and, for each entry after
the first, its difference from the first in mean Rs over seeds with a 95% Welch
interval (seeds as the unit). ``--out`` also writes it as markdown.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from navjax.evaluation import tables


def read_entry(entry: str) -> tuple[str, list[dict]]:
    label, sep, rest = entry.partition("=")
    if not sep or not label or not rest:
        raise SystemExit(f"variants: {entry!r} is not LABEL=CSV[:MODEL]")
    path, _, model = rest.partition(":")
    if not Path(path).is_file():
        raise SystemExit(f"variants: {path!r} (in {entry!r}) does not exist")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    models = sorted({r["model"] for r in rows})
    if model:
        rows = [r for r in rows if r["model"] == model]
        if not rows:
            raise SystemExit(f"variants: no rows of model {model!r} in {path}; it has {models}")
    elif len(models) != 1:
        raise SystemExit(f"variants: {path} holds models {models}; name one as {entry}:MODEL")
    return label, [dict(r, model=label) for r in rows]


def report(entries: list[tuple[str, list[dict]]]) -> str:
    rows = [r for _, rs in entries for r in rs]
    pooled = tables.pool(rows)
    scenes = tables.DENSITY + tables.DYNAMIC
    short = [tables.short_name(s) for s in scenes]
    lines = [
        "### Rs (%) on the paper's scenes, seeds pooled",
        "",
        "| variant | seeds | " + " | ".join(short) + " | mean |",
        "|" + " --- |" * (len(scenes) + 3),
    ]
    for label, _ in entries:
        cells = [pooled.get((label, s)) for s in scenes]
        rates = [100 * c["successes"] / c["episodes"] for c in cells if c]
        seeds = max((c["seeds"] for c in cells if c), default=0)
        mean = f"{sum(rates) / len(rates):.1f}" if len(rates) == len(scenes) else "-"
        text = [f"{100 * c['successes'] / c['episodes']:.1f}" if c else "-" for c in cells]
        lines.append(f"| {label} | {seeds} | " + " | ".join(text) + f" | {mean} |")
    out = "\n".join(lines) + "\n"
    base = entries[0][0]
    claims = [(label, base) for label, _ in entries[1:]]
    if claims:
        out += "\n" + tables.comparisons(rows, claims, title=f"Against {base}, seeds as the unit")
    return out


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("entries", nargs="+", help="LABEL=CSV[:MODEL]")
    ap.add_argument("--out", help="also write the report here (markdown)")
    args = ap.parse_args(argv)
    entries = [read_entry(e) for e in args.entries]
    labels = [label for label, _ in entries]
    if len(set(labels)) != len(labels):
        raise SystemExit(f"variants: labels must differ, got {labels}")
    text = report(entries)
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
    return text


if __name__ == "__main__":
    main(sys.argv[1:])
