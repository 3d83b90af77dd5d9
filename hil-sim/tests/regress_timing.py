"""Times `aplomb regress` and prints a table (run by hand, from the repository root, after
`cargo build -p aplomb-cli`):

    hil-sim/.venv/bin/python hil-sim/tests/regress_timing.py [--aplomb target/debug/aplomb] [--rounds 3]

Per round, interleaved so that the machine's load falls on every row alike: `aplomb regress
tests/scenarios`; a generated batch of 200 scenarios (generate_batch.py) on one shard with
every core, then as two shards side by side with one thread each, then their merge. The
table gives the median and range of each row's wall time and the ratio of the sharded run to
the unsharded one; the merged JUnit report is then validated against the schemas of
tests/schemas/ (xmlschema).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import subprocess
import tempfile
import time

import xmlschema

import generate_batch

REPO = pathlib.Path(__file__).resolve().parents[2]
SCHEMAS = pathlib.Path(__file__).resolve().parent / "schemas"
SHARD_VARIABLES = ("APLOMB_SHARD", "JOB_COMPLETION_INDEX", "SLURM_ARRAY_TASK_ID", "CI_NODE_INDEX", "CIRCLE_NODE_INDEX", "BUILDKITE_PARALLEL_JOB")


def timed(commands: list[list[str]]) -> float:
    """Runs the commands side by side; the wall time until the last ends, s."""
    env = {k: v for k, v in os.environ.items() if k not in SHARD_VARIABLES}
    start = time.monotonic()
    procs = [subprocess.Popen(c, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for c in commands]
    for p in procs:
        p.wait()
    return time.monotonic() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--aplomb", type=pathlib.Path, default=REPO / "target" / "debug" / "aplomb")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    aplomb = str(args.aplomb.resolve())
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        batch = tmp / "batch200"
        generate_batch.write(batch, 200)

        def out(name: str) -> list[str]:
            return ["--json", str(tmp / f"{name}.json"), "--junit", str(tmp / f"{name}.xml"), "--cases", str(tmp / "cases")]

        rows: dict[str, list[float]] = {k: [] for k in ("tests/scenarios (6 files)", "200, one shard", "200, two shards side by side", "merge of the two")}
        for _ in range(args.rounds):
            rows["tests/scenarios (6 files)"].append(timed([[aplomb, "regress", "tests/scenarios", *out("ts")]]))
            rows["200, one shard"].append(timed([[aplomb, "regress", str(batch), *out("whole")]]))
            rows["200, two shards side by side"].append(
                timed([[aplomb, "regress", str(batch), "--shard", f"{k}/2", "--threads", "1", *out(f"part{k}")] for k in (1, 2)])
            )
            merge = [aplomb, "regress", "merge", str(tmp / "part1.json"), str(tmp / "part2.json")]
            rows["merge of the two"].append(timed([merge + ["--json", str(tmp / "merged.json"), "--junit", str(tmp / "merged.xml")]]))
        cores = os.cpu_count()
        load = os.getloadavg()[0]
        print(f"aplomb regress, {args.aplomb}, {cores} cores, load {load:.1f}, {args.rounds} rounds")
        print(f"| {'run':30} | median s | range s |")
        print(f"|{'-' * 32}|---------:|--------:|")
        for name, times in rows.items():
            print(f"| {name:30} | {statistics.median(times):8.2f} | {min(times):.2f}–{max(times):.2f} |")
        ratio = statistics.median(rows["200, two shards side by side"]) / statistics.median(rows["200, one shard"])
        print(f"two shards side by side / one shard: {ratio:.2f}")
        for name in ("ant", "jenkins"):
            schema = xmlschema.XMLSchema10(str(SCHEMAS / f"junit-{name}.xsd"))
            errors = list(schema.iter_errors(str(tmp / "merged.xml")))
            print(f"merged JUnit against junit-{name}.xsd: {'valid' if not errors else errors[0]}")


if __name__ == "__main__":
    main()
