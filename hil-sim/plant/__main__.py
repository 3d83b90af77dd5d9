"""`python -m plant SCENARIO --out DIR`: one hil-sim run with a report (run from hil-sim/)."""

import argparse
import json
import pathlib

from . import report, run


def main() -> None:
    paths = run.default_paths()
    parser = argparse.ArgumentParser(prog="python -m plant", description=__doc__)
    parser.add_argument("scenario", type=pathlib.Path)
    parser.add_argument("--out", type=pathlib.Path, required=True, help="run folder")
    parser.add_argument("--robot", type=pathlib.Path, default=paths["robot"])
    parser.add_argument("--aplomb", type=pathlib.Path, default=paths["aplomb"])
    parser.add_argument("--emulator", type=pathlib.Path, default=paths["emulator"])
    parser.add_argument("--rate", type=float, default=100.0, help="control rate, Hz")
    parser.add_argument("--timestep", type=float, default=0.002, help="MuJoCo timestep, s")
    parser.add_argument(
        "--checkpoint", action="append", default=[], help="LABEL:TIME:EFFECTOR, hand error at controller TIME s"
    )
    args = parser.parse_args()
    checkpoints = []
    for c in args.checkpoint:
        label, time, effector = c.split(":")
        checkpoints.append((label, float(time), effector))
    config = run.RunConfig(
        scenario=args.scenario, out=args.out, aplomb=args.aplomb, emulator=args.emulator, robot=args.robot,
        rate=args.rate, lockstep=1.0 / args.rate, timestep=args.timestep,
    )
    out = report.run_and_report(config, checkpoints)
    out.pop("result")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
