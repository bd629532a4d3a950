"""Seconds per chunk of the A/B runs beside this file (ab.sh): the chunks after the first,
the held-out evaluation's chunk left out, per run; and the matmul speed of each."""

import json
from pathlib import Path

HERE = Path(__file__).parent
for run in ("p512-r1", "p96-r1", "p512-r2", "p96-r2"):
    rows = [json.loads(x) for x in (HERE / run / "metrics.jsonl").read_text().splitlines()]
    t = [r["time_s"] for r in rows]
    evals = {r["chunk"] for r in rows if "heldout_Rs" in r}
    dts = [
        b - a for a, b, r in zip(t[:-1], t[1:], rows[:-1], strict=True) if r["chunk"] not in evals
    ]
    held = [r["heldout_Rs"] for r in rows if "heldout_Rs" in r]
    gflops = json.loads((HERE / run / "summary.json").read_text())["machine"]["matmul_gflops"]
    print(
        f"{run}: first chunk {t[0]:.1f} s; later chunks {min(dts):.2f}-{max(dts):.2f} s, "
        f"mean {sum(dts) / len(dts):.2f} s; held-out Rs {held}; "
        f"matmul {gflops}"
    )
