"""``python -m navjax.export``: a run's deterministic actor as ONNX, checked against
JAX on observations from real flights.

    python -m navjax.export --run runs/fast --onnx policy.onnx

needs the ``export`` extra (``pip install 'navjax[export]'``: jax2onnx, onnxruntime).
The model and its metadata are described in `navjax.interop.onnx`, whose functions are
importable from here too.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import navjax
from navjax.interop.onnx import (
    META_FIELDS,
    ExportError,
    export_onnx,
    flight_observations,
    onnx_actions,
    to_onnx_model,
)
from navjax.policy import PolicyError, load_policy

__all__ = [
    "META_FIELDS",
    "ExportError",
    "export_onnx",
    "flight_observations",
    "main",
    "onnx_actions",
    "to_onnx_model",
]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m navjax.export", description="Export a trained policy as ONNX."
    )
    ap.add_argument("--run", required=True, help="run directory (or policy directory)")
    ap.add_argument("--onnx", required=True, help="the .onnx file to write")
    ap.add_argument(
        "--check",
        type=int,
        default=10_000,
        help="observations from real flights to compare ONNX with JAX on (0: none)",
    )
    args = ap.parse_args(argv)
    if args.check < 0:
        print(f"error: --check={args.check} must be >= 0", file=sys.stderr)
        return 2
    try:
        policy = load_policy(args.run)
        diff = export_onnx(policy, args.onnx, args.check)
    except (PolicyError, ExportError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    size = Path(args.onnx).stat().st_size
    print(
        f"wrote {args.onnx} ({size:,} bytes): observation (B, "
        f"{navjax.make_env('train', state_space=policy.state_space)[1].observation_size}) "
        f"[{policy.state_space}] -> action (B, 2)"
    )
    if diff is not None:
        print(
            f"onnxruntime against JAX on {args.check:,} flight observations: max |diff| {diff:.2e}"
        )
        if diff > 1e-5:
            print(
                f"error: the ONNX policy differs from JAX by {diff:.2e} (> 1e-5)", file=sys.stderr
            )
            return 1
    return 0


if __name__ == "__main__":
    from navjax import shutdown

    shutdown.exit(main())
