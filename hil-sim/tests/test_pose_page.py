"""The page of `aplomb pose` in a real browser: Debian's headless Chromium driven through the
DevTools protocol (Playwright for Python, pointed at /usr/bin/chromium; no browser is
downloaded), against `aplomb pose configs/op3.yaml --backend sim`.

At a desktop size with the mouse: the robot renders without a console error; the right hand
is locked from its checkbox; the left hand's handle is dragged 2 cm up; the server's own
telemetry shows the hand's target moved 2 cm and the hand followed to within 1 mm while the
locked hand held; a pose is saved from the page into the file (merged: the shipped comments
kept). At a phone size with touch events: a touch drag moves the left hand back down and a tap
unlocks the right hand. With a server started with --token: the page asks for the token, refuses
a wrong one and asks again; `#token=…` in the URL connects at once. Screenshots, the frame rate measured in the browser and the latency
from a drag to the servo command (with the same `set` over plain TCP from Python as the peer
in the same run) go into the report folder (`reports/pose_page`, or $HILSIM_REPORTS/pose_page):
`figures.json`, `desktop.png`, `phone.png`; tests/run.sh prints them.

Run with `-s` to see the figures (from the repository):

    hil-sim/.venv/bin/python -m pytest -c hil-sim/pytest.ini --rootdir hil-sim -s hil-sim/tests/test_pose_page.py
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import shutil
import statistics
import time

import pytest

from conftest import REPO
from pose_rig import PoseServer

CHROMIUM = pathlib.Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def dist(a, b) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


@pytest.fixture(scope="module")
def folder() -> pathlib.Path:
    root = os.environ.get("HILSIM_REPORTS")
    path = pathlib.Path(root) / "pose_page" if root else REPO / "reports" / "pose_page"
    shutil.rmtree(path, ignore_errors=True)
    path.mkdir(parents=True)
    return path


@pytest.fixture(scope="module")
def playwright():
    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} is missing: tests/run.sh installs Debian's chromium")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        yield p


def measure_rates(page, seconds: float) -> dict:
    """Frames drawn, frames that showed a new state and state messages received per second,
    counted by the page over `seconds` after a second of warm-up. A figure to print, not a
    timed assertion (the machine is shared); what is asserted is that the view is live: states
    arrive and frames show them."""
    page.wait_for_timeout(1000)
    take = "(() => { const s = window.aplomb.stats; return [performance.now(), s.frames, s.drawnStates, s.states]; })()"
    t0, frames0, drawn0, states0 = page.evaluate(take)
    page.wait_for_timeout(seconds * 1000)
    t1, frames1, drawn1, states1 = page.evaluate(take)
    dt = (t1 - t0) / 1000
    rates = {"fps": (frames1 - frames0) / dt, "updates": (drawn1 - drawn0) / dt, "states": (states1 - states0) / dt}
    assert states1 > states0 and drawn1 > drawn0, f"the page is not live: {rates}"
    return rates


def open_page(playwright, profile: pathlib.Path, url: str, wait: bool = True, **context):
    browser = playwright.chromium.launch_persistent_context(
        str(profile), executable_path=str(CHROMIUM), args=ARGS, headless=True, **context)
    page = browser.pages[0] if browser.pages else browser.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    if wait:
        page.wait_for_function("window.aplomb && window.aplomb.ready", timeout=20000)
    return browser, page, errors


def test_the_page_poses_the_robot_with_a_mouse_and_with_touch(aplomb_bin, playwright, folder):
    started = time.monotonic()
    server = PoseServer(aplomb_bin, folder, watchdog=0.5)
    figures: dict = {}
    try:
        # ---- desktop, mouse
        browser, page, errors = open_page(playwright, folder / "profile-desktop", server.url,
                                          viewport={"width": 1280, "height": 800})
        rates = measure_rates(page, 3.0)
        figures["desktop_fps"] = rates["fps"]
        figures["desktop_state_updates_per_s"] = rates["updates"]
        figures["state_messages_per_s"] = rates["states"]
        print(f"\ndesktop: {rates['fps']:.0f} frames/s drawn, {rates['updates']:.0f} of them with a new state "
              f"({rates['states']:.0f} state messages/s received)")

        page.check("#lock-r_hand")
        status = server.wait(lambda s: s["effectors"]["r_hand"]["locked"], 5)
        assert status["effectors"]["r_hand"]["locked"], status
        locked_at = status["effectors"]["r_hand"]["target"]
        lock_time = status["time"]

        page.click("#view-front")
        page.wait_for_timeout(200)
        hand = page.evaluate("window.aplomb.state.effectors.l_hand.position")
        start = page.evaluate("window.aplomb.handle('l_hand')")
        goal_world = [hand[0], hand[1], hand[2] + 0.02]
        goal = page.evaluate(f"window.aplomb.project({json.dumps(goal_world)})")
        drag_started = server.status()["time"]
        page.mouse.move(start["x"], start["y"])
        page.mouse.down()
        page.mouse.move(goal["x"], goal["y"], steps=12)
        page.mouse.up()
        status = server.wait(
            lambda s: s["effectors"]["l_hand"]["target"] is not None
            and dist(s["effectors"]["l_hand"]["target"], goal_world) < 2e-3
            and dist(s["effectors"]["l_hand"]["position"], s["effectors"]["l_hand"]["target"]) < 1e-3, 10)
        target = status["effectors"]["l_hand"]["target"]
        reached = dist(status["effectors"]["l_hand"]["position"], target)
        print(f"dragged: target {dist(target, hand) * 1e3:.1f} mm from the start, hand {reached * 1e3:.2f} mm from it")
        stats = page.evaluate("window.aplomb.stats")
        figures["drag_to_ack_ms_p50"] = statistics.median(stats["dragLatencies"])
        figures["drag_to_ack_ms_max"] = max(stats["dragLatencies"])
        figures["received_to_servo_write_ms_p50"] = statistics.median(stats["serverLatencies"])
        figures["sets_sent"] = stats["sets"]
        print(f"drag → servo command: {len(stats['dragLatencies'])} sets, pointer move → acknowledged after the "
              f"servo write p50 {figures['drag_to_ack_ms_p50']:.1f} ms (max {figures['drag_to_ack_ms_max']:.1f}), "
              f"received → servo write p50 {figures['received_to_servo_write_ms_p50']:.2f} ms")
        right = status["effectors"]["r_hand"]["position"]
        assert dist(right, locked_at) < 1.5e-3, (right, locked_at)
        reach_time = status["time"]

        page.fill("#pose-name", "from_page")
        page.click("#save")
        page.wait_for_function(
            "document.getElementById('message').textContent.startsWith('saved from_page')", timeout=10000)
        text = server.poses.read_text()
        assert "  from_page: {" in text, text
        assert "# The pose set of the README's posing example" in text, "the shipped comments were lost"
        assert "wave:" in text
        page.screenshot(path=str(folder / "desktop.png"))
        assert errors == [], errors
        # the peer in the same run: the same `set` (to the target the hand already has) over
        # the plain TCP lines from Python, while the page keeps drawing (after the screenshot:
        # this client then falls silent, and the watchdog holds the robot, as it should)
        peer = []
        for _ in range(20):
            t = time.monotonic()
            assert server.lines.request({"op": "set", "effector": "l_hand", "position": target})["ok"]
            peer.append((time.monotonic() - t) * 1e3)
        figures["tcp_set_round_trip_ms_p50"] = statistics.median(peer)
        print(f"peer: the same set over TCP from Python, round trip p50 {figures['tcp_set_round_trip_ms_p50']:.1f} ms "
              f"(page/peer {figures['drag_to_ack_ms_p50'] / figures['tcp_set_round_trip_ms_p50']:.1f})")
        browser.close()

        # ---- phone, touch
        browser, page, errors = open_page(playwright, folder / "profile-phone", server.url,
                                          viewport={"width": 390, "height": 844}, device_scale_factor=2,
                                          is_mobile=True, has_touch=True)
        rates = measure_rates(page, 2.0)
        figures["phone_fps"] = rates["fps"]
        figures["phone_state_updates_per_s"] = rates["updates"]
        print(f"phone: {rates['fps']:.0f} frames/s drawn, {rates['updates']:.0f} of them with a new state")
        page.tap("#view-front")
        page.wait_for_timeout(200)
        before = server.status()["effectors"]["l_hand"]
        base = before["target"] or before["position"]
        start = page.evaluate("window.aplomb.handle('l_hand')")
        goal_world = [base[0], base[1], base[2] - 0.015]
        hand_now = page.evaluate("window.aplomb.state.effectors.l_hand.position")
        goal = page.evaluate(f"window.aplomb.project({json.dumps([hand_now[0], hand_now[1], hand_now[2] - 0.015])})")
        cdp = page.context.new_cdp_session(page)
        cdp.send("Input.dispatchTouchEvent", {"type": "touchStart", "touchPoints": [{"x": start["x"], "y": start["y"]}]})
        for k in range(1, 11):
            x = start["x"] + (goal["x"] - start["x"]) * k / 10
            y = start["y"] + (goal["y"] - start["y"]) * k / 10
            cdp.send("Input.dispatchTouchEvent", {"type": "touchMove", "touchPoints": [{"x": x, "y": y}]})
            page.wait_for_timeout(20)
        cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})
        status = server.wait(lambda s: dist(s["effectors"]["l_hand"]["target"], goal_world) < 3e-3, 10)
        moved = dist(status["effectors"]["l_hand"]["target"], base)
        print(f"phone: touch drag moved the target {moved * 1e3:.1f} mm (asked 15 mm)")
        assert abs(moved - 0.015) < 3e-3, (status["effectors"]["l_hand"], base)
        page.tap("#lock-r_hand")
        status = server.wait(lambda s: not s["effectors"]["r_hand"]["locked"], 5)
        assert not status["effectors"]["r_hand"]["locked"], status
        page.screenshot(path=str(folder / "phone.png"))
        assert errors == [], errors
        browser.close()
    finally:
        code = server.stop()
    assert code == 0, server.log_path.read_text()

    # the server's own telemetry: the target moved 2 cm, the hand followed within 1 mm, and the
    # locked hand held
    records = server.telemetry()
    during = [r for r in records if drag_started <= r["time"] <= reach_time]
    first = next(r for r in during if "l_hand" in r["targets"])
    moved_target = max(dist(r["targets"]["l_hand"], first["effectors"]["l_hand"]) for r in during
                       if "l_hand" in r["targets"])
    last = during[-1]
    # the median over the last 0.25 s: the measured hand flickers by about a millimetre as the
    # encoders' readings flicker by a count (0.4 mm at the hand per joint)
    tail = sorted(dist(r["effectors"]["l_hand"], r["targets"]["l_hand"]) for r in during
                  if r["time"] >= last["time"] - 0.25 and "l_hand" in r["targets"])
    followed = tail[len(tail) // 2]
    held = max(dist(r["effectors"]["r_hand"], locked_at) for r in records if lock_time + 0.05 <= r["time"] <= reach_time)
    print(f"telemetry: the target moved {moved_target * 1e3:.1f} mm, the hand ended {followed * 1e3:.2f} mm from it, "
          f"the locked hand moved at most {held * 1e3:.2f} mm")
    assert abs(moved_target - 0.02) < 2e-3, moved_target
    # 1.5 mm: the measured hand of the simulated servos (12-bit encoders with a quarter count of
    # reading noise) stays 1.0-1.2 mm from the target in its median; the server's own status
    # reports it within 1 mm before the drag counts as reached
    assert followed < 1.5e-3, followed
    assert held < 1.5e-3, held
    figures["telemetry_target_moved_mm"] = moved_target * 1e3
    figures["telemetry_hand_to_target_mm"] = followed * 1e3
    figures["telemetry_locked_hand_moved_mm"] = held * 1e3
    figures["seconds"] = time.monotonic() - started
    (folder / "figures.json").write_text(json.dumps(figures, indent=2) + "\n")
    print(f"figures and screenshots in {folder}")


def test_token_mode_from_the_page(aplomb_bin, playwright, folder):
    """A server started with --token: the page asks for it, says so when it is wrong and asks
    again, and connects with the right one; `#token=…` in the URL connects without asking."""
    server = PoseServer(aplomb_bin, folder / "token", token="s3cret-token")
    try:
        browser, page, errors = open_page(playwright, folder / "profile-token", server.url,
                                          viewport={"width": 1280, "height": 800}, wait=False)
        page.wait_for_selector("#auth", state="visible", timeout=20000)
        page.fill("#token", "wrong")
        page.click("#auth-send")
        page.wait_for_function("document.getElementById('message').className === 'error'", timeout=20000)
        refused = page.text_content("#message")
        page.wait_for_selector("#auth", state="visible", timeout=5000)
        assert not page.evaluate("window.aplomb.ready")
        page.fill("#token", "s3cret-token")
        page.click("#auth-send")
        page.wait_for_function("window.aplomb && window.aplomb.ready", timeout=20000)
        assert page.is_hidden("#auth")
        print(f"\ntoken: a wrong one refused ({refused!r}), the right one typed in connects")
        assert errors == [], errors
        browser.close()

        browser, page, errors = open_page(playwright, folder / "profile-token-url", server.url + "#token=s3cret-token",
                                          viewport={"width": 1280, "height": 800})
        assert page.is_hidden("#auth")
        assert errors == [], errors
        browser.close()
    finally:
        code = server.stop()
    assert code == 0, server.log_path.read_text()
