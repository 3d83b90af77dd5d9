"""A running `aplomb pose` for tests: the server on a free port with the simulated backend, its
report folder, and a JSON-lines client over plain TCP on the same port."""

from __future__ import annotations

import json
import pathlib
import shutil
import signal
import socket
import subprocess
import time

from conftest import REPO


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Lines:
    """One request, one reply, over the server's plain TCP JSON lines (unsolicited lines skipped)."""

    def __init__(self, port: int, token: str | None = None):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self.file = self.sock.makefile("rwb")
        if token is not None:
            reply = self.request({"op": "auth", "token": token})
            assert reply["ok"], reply

    def request(self, body: dict) -> dict:
        self.file.write(json.dumps(body).encode() + b"\n")
        self.file.flush()
        while True:
            reply = json.loads(self.file.readline())
            if "event" not in reply:
                return reply

    def close(self):
        self.file.close()
        self.sock.close()


class PoseServer:
    """`aplomb pose configs/op3.yaml --backend sim` with its pose file (a copy of the shipped
    pose set) and report in `folder`; or, with `default_poses`, `aplomb pose ROBOT` run in
    `folder` without `--poses` (the server picks the robot's own file, poses/<name>.yaml); with
    `token`, started with `--token` (the test's own client authenticates first)."""

    def __init__(self, aplomb: pathlib.Path, folder: pathlib.Path, watchdog: float = 0.5,
                 robot: pathlib.Path = REPO / "configs" / "op3.yaml", default_poses: str | None = None,
                 token: str | None = None):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        poses = []
        if default_poses is None:
            self.poses = folder / "poses.yaml"
            shutil.copy(REPO / "configs" / "poses" / "op3.yaml", self.poses)
            poses = ["--poses", str(self.poses)]
        else:
            self.poses = folder / "poses" / f"{default_poses}.yaml"
        suffix = "" if default_poses is None else f"-{default_poses}"
        self.report = folder / f"report{suffix}"
        self.port = free_port()
        self.log_path = folder / f"server{suffix}.log"
        self.log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            [str(aplomb), "pose", str(robot), "--backend", "sim", "--bind", f"127.0.0.1:{self.port}",
             *poses, "--report", str(self.report), "--watchdog", str(watchdog),
             *(["--token", token] if token is not None else [])],
            cwd=folder, stdout=self.log, stderr=subprocess.STDOUT,
        )
        self.url = f"http://127.0.0.1:{self.port}/"
        deadline = time.monotonic() + 60
        while True:
            assert self.proc.poll() is None, self.log_path.read_text()
            try:
                self.lines = Lines(self.port, token)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.wait(lambda s: s["mode"] == "running", 30)

    def status(self) -> dict:
        reply = self.lines.request({"op": "status"})
        assert reply["ok"], reply
        return reply

    def wait(self, done, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            status = self.status()
            if done(status) or time.monotonic() > deadline:
                return status
            time.sleep(0.05)

    def stop(self) -> int:
        """Stops the server safely (SIGINT): the telemetry and summary are complete after this."""
        self.lines.close()
        self.proc.send_signal(signal.SIGINT)
        code = self.proc.wait(timeout=30)
        self.log.close()
        return code

    def telemetry(self) -> list[dict]:
        text = (self.report / "telemetry.jsonl").read_text()
        return [json.loads(line) for line in text.splitlines()]
