"""Writes a generated batch of regression scenarios for `aplomb regress` (sizes, shards, merges).

    python hil-sim/tests/generate_batch.py OUT [--count 200]

The batch mixes the robots of configs/: SO-ARM100 reaches (offsets on a grid, `arm/`), OP3
stands on both feet with one seed each (`op3/stand/`) and OP3 hand reaches on both feet
(`op3/reach/`), in that rotation, every file naming its robot by a path relative to itself.
All of them pass on the simulated backend; the figures of the regress section of README.md
come from 200 of them.
"""

from __future__ import annotations

import argparse
import os
import pathlib

REPO = pathlib.Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"


def scenarios(count: int) -> dict[str, str]:
    """{relative path: text} of `count` scenarios."""
    out = {}
    for i in range(count):
        kind, k = i % 3, i // 3
        if kind == 0:
            dx = 0.04 - 0.005 * (k % 7)
            dz = -0.75 * dx + 0.005 * (k // 7 % 3)
            out[f"arm/reach-{k:03}.yaml"] = (
                f"name: arm reach {k}\nrobot: ROBOT(so_arm100)\nduration: 4.0\nseed: {i}\n"
                f"events:\n  - {{at: 1.6, effector: tool, offset: [{dx:.3f}, 0.0, {dz:.3f}], over: 1.5}}\n"
                "assert:\n  max_reach_error: {tool: 0.008}\n  no_fault: true\n"
            )
        elif kind == 1:
            out[f"op3/stand/stand-{k:03}.yaml"] = (
                f"name: stand {k}\nrobot: ROBOT(op3)\nduration: 2.5\nseed: {i}\n"
                "assert:\n  min_margin: 0.03\n  no_fault: true\n"
            )
        else:
            dy = 0.005 * (k % 5)
            out[f"op3/reach/reach-{k:03}.yaml"] = (
                f"name: hand reach {k}\nrobot: ROBOT(op3)\nduration: 3.5\nseed: {i}\n"
                f"events:\n  - {{at: 1.8, effector: l_hand, offset: [0.02, {dy:.3f}, 0.01], over: 1.0}}\n"
                "assert:\n  max_reach_error: {l_hand: 0.005}\n  min_margin: 0.02\n"
            )
    return out


def write(folder: pathlib.Path, count: int) -> list[pathlib.Path]:
    """Writes the batch into `folder` (emptied of earlier generated files) and returns the files."""
    written = []
    for relative, text in scenarios(count).items():
        path = folder / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        for name in ("so_arm100", "op3"):
            robot = os.path.relpath(CONFIGS / f"{name}.yaml", path.parent)
            text = text.replace(f"ROBOT({name})", robot)
        path.write_text(text)
        written.append(path)
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=pathlib.Path, help="folder to write the batch into")
    parser.add_argument("--count", type=int, default=200)
    args = parser.parse_args()
    files = write(args.out, args.count)
    print(f"{len(files)} scenarios in {args.out}")


if __name__ == "__main__":
    main()
