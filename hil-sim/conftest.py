"""Shared fixtures of hil-sim's test suite: paths, ../shared, and the project's binaries."""

import os
import pathlib
import subprocess

import pytest

HIL_SIM = pathlib.Path(__file__).resolve().parent
REPO = HIL_SIM.parent
SHARED = (REPO / ".." / "shared").resolve()
MODELS = SHARED / "models"


def target_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))


def cargo_bin(name: str, package: str, features: tuple[str, ...] = ()) -> pathlib.Path:
    """Builds binary `name` of `package` (debug profile, with `features`) and returns its path."""
    command = ["cargo", "build", "--quiet", "-p", package, "--bin", name]
    if features:
        command += ["--features", ",".join(features)]
    subprocess.run(command, cwd=REPO, check=True)
    path = target_dir() / "debug" / name
    assert path.exists(), f"cargo built {name} but {path} is missing"
    return path


@pytest.fixture(scope="session")
def aplomb_bin() -> pathlib.Path:
    """The `aplomb` command-line tool, freshly built."""
    return cargo_bin("aplomb", "aplomb-cli")


@pytest.fixture(scope="session")
def shared_models() -> pathlib.Path:
    """../shared/models, or a skip that says so when it is absent."""
    if not MODELS.is_dir():
        pytest.skip(f"skipped: {MODELS} not found (../shared is absent)")
    return MODELS
