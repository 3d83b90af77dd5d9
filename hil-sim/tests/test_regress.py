"""`aplomb regress` as CI systems and clusters use it:

- the MuJoCo tier, `aplomb regress tests/regress --plant mujoco`: two OP3 scenarios through
  hil-sim's plant (one passes, one fails its assertion and keeps its run folder) and an arm
  scenario the plant skips (its servos are not Dynamixel); each MuJoCo run is real time (≈ 8 s);
- its message when hil-sim's Python environment is missing;
- the JUnit reports of both tiers and of a merge against two JUnit schemas (the Ant schema and
  the Jenkins xUnit plugin's, in schemas/) with xmlschema, and read by junitparser, figure by
  figure against the JSON summary;
- shards of a generated batch (generate_batch.py, reduced to 12 files here) given by batch
  engines' variables, merged back into the unsharded summary.

Run with `-s` to see the figures (from hil-sim/): `.venv/bin/python -m pytest -s tests/test_regress.py`
"""

from __future__ import annotations

import datetime
import json
import os
import pathlib
import shutil
import socket
import subprocess

import junitparser
import pytest
import xmlschema

import generate_batch
from conftest import HIL_SIM, REPO, cargo_bin

SCHEMAS = HIL_SIM / "tests" / "schemas"
MUJOCO_BATCH = HIL_SIM / "tests" / "regress"
SHARD_VARIABLES = [
    "APLOMB_SHARD", "APLOMB_SHARD_COUNT", "JOB_COMPLETION_INDEX", "SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_MIN",
    "SLURM_ARRAY_TASK_MAX", "SLURM_ARRAY_TASK_STEP", "SLURM_ARRAY_TASK_COUNT", "CI_NODE_INDEX", "CI_NODE_TOTAL",
    "CIRCLE_NODE_INDEX", "BUILDKITE_PARALLEL_JOB", "APLOMB_HIL_SIM",
]


@pytest.fixture(scope="module")
def aplomb() -> pathlib.Path:
    """aplomb, with the Dynamixel emulator built beside it (the MuJoCo tier looks there)."""
    cargo_bin("aplomb-dxl-emulator", "aplomb-hal-dynamixel", ("emulator",))
    return cargo_bin("aplomb", "aplomb-cli")


def regress(aplomb: pathlib.Path, *args, env: dict | None = None) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items() if k not in SHARD_VARIABLES}
    clean.update(env or {})
    return subprocess.run([str(aplomb), "regress", *map(str, args)], cwd=REPO, capture_output=True, text=True, env=clean)


def outputs(folder: pathlib.Path) -> list:
    return ["--json", folder / "summary.json", "--junit", folder / "junit.xml", "--cases", folder / "cases"]


def by_file(summary: dict) -> dict:
    return {s["file"]: s for s in summary["scenarios"]}


# -- the MuJoCo tier ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def mujoco_tier(aplomb, tmp_path_factory):
    out = tmp_path_factory.mktemp("mujoco-tier")
    run = regress(aplomb, "hil-sim/tests/regress", "--plant", "mujoco", *outputs(out))
    summary = json.loads((out / "summary.json").read_text())
    print(f"\n[mujoco tier] {run.stdout.strip()}")
    return run, summary, out


def test_the_mujoco_tier_runs_the_folder_through_the_plant_with_the_same_reports(mujoco_tier, aplomb, tmp_path):
    run, summary, out = mujoco_tier
    assert run.returncode != 0, "a failing scenario fails the run"
    assert summary["plant"] == "mujoco"
    assert (summary["passed"], summary["failed"], summary["errors"], summary["skipped"]) == (1, 1, 0, 1), run.stdout
    results = by_file(summary)
    reach, precise, arm = results["reach.yaml"], results["too-precise.yaml"], results["arm/reach.yaml"]
    print(
        f"  reach.yaml: hand {reach['final_reach_error']['l_hand'] * 1e3:.2f} mm, MuJoCo margin "
        f"{reach['min_margin'] * 1e3:.1f} mm, {reach['faults']} faults, {reach['wall_time']:.1f} s"
    )
    assert reach["status"] == "passed"
    assert reach["final_reach_error"]["l_hand"] < 0.01 and reach["min_margin"] > 0.02
    assert reach["tick_time"]["p50"] > 0 and reach["ticks"] > 350
    assert not (out / "cases" / "reach.yaml").exists(), "a passing case keeps no folder"

    # the failing case keeps its run folder; the verdict is MuJoCo's hand, as the plant measured it
    assert precise["status"] == "failed"
    assert precise["messages"][0].startswith("final reach error of `l_hand`") and "(in MuJoCo)" in precise["messages"][0]
    kept = pathlib.Path(precise["report"])
    assert kept == out / "cases" / "too-precise.yaml"
    for name in ["report.json", "truth.jsonl", "margin.svg", "aplomb/telemetry.jsonl", "aplomb/summary.json", "plant.log"]:
        assert (kept / name).is_file(), name
    plant_report = json.loads((kept / "report.json").read_text())
    hand = next(h for h in plant_report["hand"] if h["label"] == "final-l_hand")
    assert precise["final_reach_error"]["l_hand"] == hand["error_world"]
    assert precise["min_margin"] == plant_report["margins"]["min_mujoco"]

    assert arm["status"] == "skipped" and "Dynamixel" in arm["messages"][0]

    # the simulated tier runs the same folder as the same batch; the arm runs there
    sim = regress(aplomb, "hil-sim/tests/regress", *outputs(tmp_path))
    sim_summary = json.loads((tmp_path / "summary.json").read_text())
    assert sim_summary["batch"] == summary["batch"]
    sim_results = by_file(sim_summary)
    print(
        f"  simulated tier: {sim.stdout.strip().splitlines()[-1]}; reach.yaml hand "
        f"{sim_results['reach.yaml']['final_reach_error']['l_hand'] * 1e3:.2f} mm"
    )
    assert {f: r["status"] for f, r in sim_results.items()} == {
        "arm/reach.yaml": "passed", "reach.yaml": "passed", "too-precise.yaml": "failed",
    }


def test_without_hil_sims_environment_the_mujoco_tier_says_how_to_install_it(aplomb, tmp_path):
    fake = tmp_path / "hil-sim"
    shutil.copytree(HIL_SIM / "plant", fake / "plant", ignore=shutil.ignore_patterns("__pycache__"))
    run = regress(aplomb, "hil-sim/tests/regress", "--plant", "mujoco", "--hil-sim", fake, *outputs(tmp_path))
    assert run.returncode != 0
    assert ".venv/bin/python is missing" in run.stderr and "setup.sh" in run.stderr, run.stderr
    assert not (tmp_path / "summary.json").exists(), "nothing ran"
    run = regress(aplomb, "hil-sim/tests/regress", "--plant", "mujoco", *outputs(tmp_path), env={"APLOMB_HIL_SIM": str(tmp_path / "nowhere")})
    assert run.returncode != 0 and "APLOMB_HIL_SIM=" in run.stderr and "not hil-sim's folder" in run.stderr, run.stderr


# -- JUnit: schemas and a consumer --------------------------------------------------------


@pytest.fixture(scope="module")
def sim_batch(aplomb, tmp_path_factory):
    """tests/scenarios plus a file that does not parse (in a subfolder) and one asserting
    overruns: every verdict but `skipped` on the simulated backend."""
    root = tmp_path_factory.mktemp("junit")
    batch = root / "sim-batch"
    shutil.copytree(REPO / "tests" / "scenarios", batch)
    for path in batch.glob("*.yaml"):
        path.write_text(path.read_text().replace("../../configs/", f"{REPO / 'configs'}/"))
    (batch / "sub").mkdir()
    (batch / "sub" / "broken.yaml").write_text("name: broken\nduration: [2.0\n")
    (batch / "overruns.yaml").write_text(f"name: overruns\nrobot: {REPO / 'configs/op3.yaml'}\nduration: 1.0\nassert: {{max_overruns: 0}}\n")
    out = root / "out"
    run = regress(aplomb, batch, *outputs(out))
    return run, json.loads((out / "summary.json").read_text()), out / "junit.xml"


@pytest.fixture(scope="module")
def schemas():
    return {name: xmlschema.XMLSchema10(str(SCHEMAS / f"junit-{name}.xsd")) for name in ("ant", "jenkins")}


def test_the_junit_reports_are_valid_against_the_ant_and_jenkins_schemas(schemas, sim_batch, mujoco_tier, merged_batch, tmp_path):
    reports = {"sim": sim_batch[2], "mujoco": mujoco_tier[2] / "junit.xml", "merged": merged_batch[1] / "junit.xml"}
    for name, path in reports.items():
        for schema_name, schema in schemas.items():
            errors = [str(e) for e in schema.iter_errors(str(path))]
            assert not errors, f"{name} against {schema_name}: {errors[:2]}"
    print(f"\n[junit] {len(reports)} reports valid against {len(schemas)} schemas (xmlschema {xmlschema.__version__})")
    # the schema is strict enough to tell: without its timestamp the suite is refused
    broken = tmp_path / "no-timestamp.xml"
    broken.write_text(reports["sim"].read_text().replace(' timestamp="', ' stamp="'))
    assert not schemas["ant"].is_valid(str(broken))


def test_junitparser_reads_what_the_summary_says(sim_batch):
    run, summary, junit = sim_batch
    assert run.returncode != 0
    assert (summary["passed"], summary["failed"], summary["errors"], summary["skipped"]) == (4, 2, 2, 0), run.stdout
    xml = junitparser.JUnitXml.fromfile(str(junit))
    suites = list(xml)
    assert len(suites) == 1
    suite = suites[0]
    assert (suite.tests, suite.failures, suite.errors, suite.skipped) == (8, 2, 2, 0)
    assert suite.hostname == socket.gethostname()
    started = datetime.datetime.fromtimestamp(summary["shards"][0]["started"], datetime.timezone.utc)
    assert suite.timestamp == started.strftime("%Y-%m-%dT%H:%M:%S")
    assert abs(suite.time - summary["wall_time"]) < 1e-3
    cases = {case.name: case for case in suite}
    assert set(cases) == set(by_file(summary))
    for name, case in cases.items():
        result = by_file(summary)[name]
        assert abs(case.time - result["wall_time"]) < 1e-3
        assert case.classname == ("sim-batch.sub" if name.startswith("sub/") else "sim-batch")
        kinds = [type(r).__name__ for r in case.result]
        expected = {"passed": [], "failed": ["Failure"], "error": ["Error"], "skipped": ["Skipped"]}[result["status"]]
        assert kinds == expected, (name, kinds)
    failure = cases["reach-too-far.yaml"].result[0]
    assert failure.type == "assertion" and failure.message.startswith("final reach error of `l_hand`")
    body = failure.text
    assert "reach error   l_hand:" in body and "overruns (reported, never asserted)" in body and "report " in body, body
    broken = cases["sub/broken.yaml"].result[0]
    assert broken.type == "scenario" and "broken.yaml:" in broken.message
    overruns = cases["overruns.yaml"].result[0]
    assert overruns.type == "scenario" and "max_overruns" in overruns.message
    print(f"\n[junitparser {junitparser.version}] {suite.tests} cases, {suite.failures} failure, {suite.errors} errors")


# -- shards of a generated batch ----------------------------------------------------------


def strip(summary: dict) -> dict:
    """What does not change from run to run: no times, hosts, shards, report folders."""
    out = {k: v for k, v in summary.items() if k not in ("shards", "shard_count", "timestamp", "hostname", "wall_time")}
    out["scenarios"] = [
        {k: v for k, v in s.items() if k not in ("tick_time", "wall_time", "overruns", "report")} for s in summary["scenarios"]
    ]
    return out


@pytest.fixture(scope="module")
def merged_batch(aplomb, tmp_path_factory):
    root = tmp_path_factory.mktemp("generated")
    batch = root / "generated"
    generate_batch.write(batch, 12)
    whole = regress(aplomb, batch, *outputs(root / "whole"))
    assert whole.returncode == 0, whole.stdout + whole.stderr
    # a GitLab parallel job and a Kubernetes Indexed Job pod: the two shards of one batch
    first = regress(aplomb, batch, *outputs(root / "1"), env={"CI_NODE_INDEX": "1", "CI_NODE_TOTAL": "2"})
    second = regress(aplomb, batch, *outputs(root / "2"), env={"JOB_COMPLETION_INDEX": "1", "APLOMB_SHARD_COUNT": "2"})
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    merged = regress(aplomb, "merge", root / "1" / "summary.json", root / "2" / "summary.json", *outputs(root / "merged")[:4])
    assert merged.returncode == 0, merged.stderr
    return root, root / "merged"


def test_the_shards_of_a_generated_batch_merge_into_the_unsharded_summary(merged_batch):
    root, merged = merged_batch
    whole = json.loads((root / "whole" / "summary.json").read_text())
    parts = [json.loads((root / k / "summary.json").read_text()) for k in ("1", "2")]
    assert [p["shards"][0]["source"] for p in parts] == ["CI_NODE_INDEX=1, CI_NODE_TOTAL=2", "JOB_COMPLETION_INDEX=1, APLOMB_SHARD_COUNT=2"]
    assert [len(p["scenarios"]) for p in parts] == [6, 6]
    merged = json.loads((merged / "summary.json").read_text())
    assert strip(merged) == strip(whole)
    assert merged["tests"] == 12 and merged["passed"] == 12
    print(
        f"\n[generated batch of 12] whole {whole['wall_time']:.1f} s; shards {parts[0]['wall_time']:.1f} s and "
        f"{parts[1]['wall_time']:.1f} s, merged identical"
    )
