"""``python -m navjax.suite``: draw an evaluation suite (fixed episodes, saved as .npz)
or describe one and write one of its episodes as a scene file.

    python -m navjax.suite make density-3 --episodes 1000 --seed 0 -o my-suite.npz
    python -m navjax.suite show suites/density-3.npz --episode 0 --yaml first.yaml
    python -m navjax.evaluate --run runs/fast --suite suites/density-3.npz

Suites themselves are `navjax.evaluation.suites` (the file format, `draw`, `save`,
`load`, `run`, `evaluate`), importable from here too.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import yaml

from navjax.env.scene_file import write_scene
from navjax.evaluation.suites import (
    ARRAYS,
    FORMAT,
    VERSION,
    Suite,
    SuiteError,
    draw,
    evaluate,
    from_arrays,
    load,
    run,
    save,
    stored_params,
)

__all__ = [
    "ARRAYS",
    "FORMAT",
    "VERSION",
    "Suite",
    "SuiteError",
    "draw",
    "evaluate",
    "from_arrays",
    "load",
    "main",
    "run",
    "save",
    "stored_params",
]

_DESCRIPTION = (
    "Evaluation suites: fixed episodes, drawn once and saved, evaluated exactly as stored."
)


def _describe(suite: Suite, path) -> str:
    m = suite.meta
    ob = suite.scenes.obstacles
    active = np.asarray(ob.active)
    moving = np.any(np.asarray(ob.velocity) != 0, axis=-1) & active
    return "\n".join(
        [
            f"{path}: {len(suite)} episodes of {m.get('scenario')} (seed {m.get('seed')}), "
            f"drawn by navjax {m.get('navjax')}",
            f"  slots {active.shape[1]} ({m['cylinder_slots']} cylinders), active per episode "
            f"{active.sum(1).min()}-{active.sum(1).max()}, moving {moving.sum(1).max()}",
            f"  timeout {suite.params.max_steps} steps of {suite.params.dt:g} s, goal radius "
            f"{suite.params.goal_radius:g} m, collision clearance "
            f"{suite.params.collision_clearance:g} m",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m navjax.suite", description=_DESCRIPTION)
    sub = ap.add_subparsers(dest="cmd", required=True)
    mk = sub.add_parser("make", help="draw a suite from a scenario and save it")
    mk.add_argument("scenario", help="a scenario name (train, density-3, dynamic-5, ...)")
    mk.add_argument("--episodes", type=int, default=1000)
    mk.add_argument("--seed", type=int, default=0)
    mk.add_argument("-o", "--out", required=True, help="the .npz file to write")
    mk.add_argument(
        "--set", nargs="*", default=[], metavar="FIELD=VALUE", help="EnvParams overrides"
    )
    sh = sub.add_parser("show", help="describe a suite; write one episode as a scene file")
    sh.add_argument("file")
    sh.add_argument("--episode", type=int, default=0)
    sh.add_argument("--yaml", help="write that episode here as a scene file")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "make":
            overrides = {}
            for item in args.set:
                k, sep, v = item.partition("=")
                if not sep:
                    raise SuiteError(f"--set {item!r}: expected FIELD=VALUE")
                overrides[k] = yaml.safe_load(v)
            suite = draw(args.scenario, args.seed, args.episodes, **overrides)
            save(suite, args.out)
            print(_describe(suite, args.out))
        else:
            suite = load(args.file)
            print(_describe(suite, args.file))
            if args.yaml:
                scene = suite.scene(args.episode)
                base = {k: v for k, v in suite.meta["params"].items() if k in _SCENE_PARAMS}
                write_scene(args.yaml, scene, "train", base)
                print(f"wrote episode {args.episode} to {args.yaml}")
    except (SuiteError, ValueError, IndexError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


# The stored parameters a scene file carries (those its episode runs under).
_SCENE_PARAMS = (
    "field_half_size",
    "dt",
    "max_speed",
    "max_yaw_rate",
    "goal_radius",
    "collision_clearance",
    "max_steps",
    "fov",
    "range_min",
    "range_max",
)


if __name__ == "__main__":
    from navjax import shutdown

    shutdown.exit(main())
