"""The browser views as a user sees them, in a real headless Chromium (Debian's
``chromium``, driven by Playwright without a browser download): the replay page from
``cpggym-ga replay --html`` opened from disk, and the live view of ``serve --viewer``
following an env that a client steps."""
import io
import json
import shutil
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, RunningServer, connect, free_port, server_binary

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# Software WebGL (SwiftShader) in a headless browser with no GPU and no display; a fresh
# profile per launch (Playwright makes one), no network services of Chromium's own.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
# A seeded tree GA's gait from the corpus that stands 20 s and goes about a metre in the
# tree and in rapier (the uncoupled network, used before, falls in both since rapier's
# default multibody damping was cleared).
BEST = ROOT / "data/corpus/evolved/free18-tree-seeded-long-g0.15-s2.json"
SIZE = {"width": 1100, "height": 650}


def ga_binary() -> str:
    return str(Path(server_binary()).with_name("cpggym-ga"))


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.fail("chromium is not installed (apt-get install -y chromium; scripts/test.sh does it)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


class Page:
    """A page with every console error, page error and non-local request it caused."""

    def __init__(self, browser, url):
        self.page = browser.new_page(viewport=SIZE)
        self.errors, self.requests = [], []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.goto(url)
        self.page.wait_for_function("window.cpggymViewer && window.cpggymViewer.ready", timeout=30000)

    def eval(self, js, arg=None):
        return self.page.evaluate(js, arg)

    def shot(self) -> np.ndarray:
        from PIL import Image
        return np.asarray(Image.open(io.BytesIO(self.page.screenshot())).convert("RGB")).astype(int)

    def close(self):
        self.page.close()


@pytest.fixture(scope="module")
def replay_page(tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer") / "walk.html"
    r = subprocess.run([ga_binary(), "replay", str(BEST), "--html", str(out), "--engine", "tree,rapier"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"replay page: {out.resolve()}" in r.stdout
    return out


def test_the_replay_page_is_one_file_that_loads_from_disk_with_no_console_errors(browser, replay_page):
    p = Page(browser, replay_page.as_uri() + "?paused")
    try:
        assert p.errors == [], p.errors
        # Nothing but the file itself (and the blob: URLs it makes of its own scripts).
        assert all(u.startswith(("file:", "blob:", "data:")) for u in p.requests), p.requests
        names = p.eval("Array.from(document.querySelectorAll('#tracks li')).map(li => li.textContent)")
        assert len(names) == 2 and names[0].startswith("tree:") and names[1].startswith("rapier (ghost):"), names
        assert p.eval("document.querySelectorAll('#plot-legend span').length") == 18
    finally:
        p.close()


def test_the_robot_shows_against_the_background_where_it_stands(browser, replay_page):
    p = Page(browser, replay_page.as_uri() + "?paused")
    try:
        p.eval("cpggymViewer.setTime(0)")
        x, y = (round(v) for v in p.eval("cpggymViewer.torsoPixel()"))
        with_robot = p.shot()
        p.eval("cpggymViewer.views.forEach(v => v.root.visible = false); cpggymViewer.setTime(0)")
        background = p.shot()
        h, w, _ = with_robot.shape
        assert 0 < x < w and 0 < y < h, (x, y)
        # Around the torso the robot covers the ground and sky: most pixels differ.
        patch = (slice(max(0, y - 15), y + 15), slice(max(0, x - 15), x + 15))
        differs = np.abs(with_robot[patch] - background[patch]).sum(axis=2) > 30
        assert differs.mean() > 0.8, differs.mean()
        # Far from it (the top left corner of the 3D view) the two are the same.
        corner = (slice(60, 90), slice(10, 40))
        assert np.abs(with_robot[corner] - background[corner]).max() <= 2
    finally:
        p.close()


def test_moving_the_time_slider_moves_the_robot(browser, replay_page):
    p = Page(browser, replay_page.as_uri())
    try:
        p.page.click("#play")  # pause: the page plays from the start
        slider = p.page.locator("#time").bounding_box()
        p.page.mouse.click(slider["x"] + 2, slider["y"] + slider["height"] / 2)
        t0, torso0 = p.eval("cpggymViewer.time"), p.eval("cpggymViewer.torso(1)")
        before = p.shot()
        # A click at two thirds of the slider: the rapier ghost, which walks on, is
        # most of a metre further.
        p.page.mouse.click(slider["x"] + slider["width"] * 2 / 3, slider["y"] + slider["height"] / 2)
        t1, torso1 = p.eval("cpggymViewer.time"), p.eval("cpggymViewer.torso(1)")
        after = p.shot()
        assert t0 < 0.5 and t1 > 10, (t0, t1)
        assert abs(torso1[0] - torso0[0]) > 0.2, (torso0, torso1)
        assert p.eval("document.getElementById('clock').textContent").startswith(f"{t1:.2f}")
        assert (np.abs(after - before).sum(axis=2) > 30).mean() > 0.01
        assert p.errors == [], p.errors
    finally:
        p.close()


def test_a_replay_file_with_missing_fields_is_refused_naming_them(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "cpggym-replay", "version": 1,
                               "tracks": [{"name": "x", "ghost": False, "scene": {"links": []}, "frames": [{"t": 0}]}]}))
    r = subprocess.run([ga_binary(), "replay", str(BEST), "--html", str(tmp_path / "p.html"), "--with", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    for field in ["title", "tracks[0].note", "tracks[0].scene.soles", "tracks[0].frames[0].poses", "tracks[0].frames[0].contacts"]:
        assert field in r.stderr, (field, r.stderr)
    assert not (tmp_path / "p.html").exists()


def page_with(browser, tmp_path, name: str, ghost) -> "Page":
    """The replay page of BEST with ``ghost`` (a replay JSON or trajectory CSV) added, paused."""
    page = tmp_path / name
    r = subprocess.run([ga_binary(), "replay", str(BEST), "--html", str(page), "--with", str(ghost)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return Page(browser, page.as_uri() + "?paused")


def test_a_trajectory_csv_goes_on_the_page_as_a_ghost_where_the_replay_was(tmp_path, browser):
    csv = tmp_path / "walk.csv"
    r = subprocess.run([ga_binary(), "replay", str(BEST), "--csv", str(csv)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    p = page_with(browser, tmp_path, "csv.html", csv)
    try:
        assert p.errors == [], p.errors
        names = p.eval("Array.from(document.querySelectorAll('#tracks li')).map(li => li.textContent)")
        assert len(names) == 2 and names[1].startswith("walk (ghost): trajectory of"), names
        # The CSV is the same replay of the same genome: its ghost stands where the
        # replayed robot does, at the start and late in the episode, which it walked.
        end = p.eval("cpggymViewer.end")
        at = {}
        for t in (0.1, end - 0.05):
            p.eval("(t) => cpggymViewer.setTime(t)", t)
            solid, ghost = p.eval("cpggymViewer.torso(0)"), p.eval("cpggymViewer.torso(1)")
            assert np.abs(np.array(solid[:3]) - np.array(ghost[:3])).max() < 0.01, (t, solid, ghost)
            at[t] = ghost
        assert abs(at[end - 0.05][0] - at[0.1][0]) > 0.05, at
        assert p.errors == [], p.errors
    finally:
        p.close()


def test_a_trajectory_csv_with_missing_columns_is_refused_naming_them(tmp_path):
    bad = tmp_path / "cut.csv"
    bad.write_text("t,x,y,z,qw,r_knee\n0.005,0,0,0.3,1,0.1\n")
    page = tmp_path / "p.html"
    r = subprocess.run([ga_binary(), "replay", str(BEST), "--html", str(page), "--with", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    assert "cut.csv: missing columns qx, qy, qz, r_shoulder_pitch," in r.stderr, r.stderr
    assert ", r_knee," not in r.stderr and "l_knee" in r.stderr, r.stderr
    assert not page.exists()


def test_the_log_scale_note_sits_above_the_plot_not_on_its_lines(tmp_path, browser, replay_page):
    # The genome's outputs stay small: a linear axis and no note.
    p = Page(browser, replay_page.as_uri() + "?paused")
    try:
        assert p.eval("document.getElementById('plot-legend').dataset.scale") == "linear"
        assert p.eval("document.getElementById('plot-scale').hidden") is True
    finally:
        p.close()
    # The same page with one oscillator run away, as a diverging CPG's do.
    html = replay_page.read_text()
    start = html.index('<script type="application/json" id="replay-data">') + len('<script type="application/json" id="replay-data">')
    stop = html.index("</script>", start)
    data = json.loads(html[start:stop])
    for f in data["tracks"][0]["frames"]:
        f["cpg"][0] = f["cpg"][0] * 1e6 + 1e5
    runaway = tmp_path / "runaway.html"
    runaway.write_text(html[:start] + json.dumps(data).replace("<", "\\u003c") + html[stop:])
    p = Page(browser, runaway.as_uri() + "?paused")
    try:
        p.eval("cpggymViewer.setTime(1)")
        assert p.eval("document.getElementById('plot-legend').dataset.scale") == "symlog"
        note = p.page.locator("#plot-scale")
        assert note.is_visible() and note.inner_text().startswith("log scale")
        box, plot = note.bounding_box(), p.page.locator("#plot").bounding_box()
        # Wholly above the canvas, and the canvas keeps its height.
        assert box["y"] + box["height"] <= plot["y"], (box, plot)
        assert plot["height"] >= 150, plot
        # No text is drawn into the canvas: its top left corner, where the note was,
        # holds only the white background and the plot's lines, in their colours.
        corner = p.eval("""() => {
            const c = document.getElementById('plot'), d = c.getContext('2d').getImageData(0, 0, 220, 18).data;
            const grey = []; for (let i = 0; i < d.length; i += 4) if (d[i] === 0x66 && d[i + 1] === 0x66 && d[i + 2] === 0x77) grey.push(i);
            return grey.length; }""")
        assert corner == 0, f"{corner} pixels of the old in-canvas note's colour"
        assert p.errors == [], p.errors
    finally:
        p.close()


# ---- the live view ----------------------------------------------------------------


def get(url, timeout=10):
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


@pytest.fixture(scope="module")
def live():
    port = free_port()
    s = RunningServer("--viewer", f"127.0.0.1:{port}")
    deadline = time.monotonic() + 20
    while True:
        try:
            get(f"http://127.0.0.1:{port}/api/envs", timeout=1)
            break
        except OSError:
            assert time.monotonic() < deadline, "the live view did not start"
            time.sleep(0.05)
    s.viewer = f"http://127.0.0.1:{port}"
    yield s
    s.stop()


def make_env(c):
    spec = c.request({"cmd": "make", "env_id": "cpggym/BioloidCPG-v0", "kwargs": {"dof": 8, "support": "arm"}})
    return spec["env"], spec["dt"], len(spec["action_names"])


def step(c, h, n_act, times):
    from cpggym.client import f32_bin
    for _ in range(times):
        c.request({"cmd": "step", "env": h, "action": f32_bin(np.zeros(n_act, np.float32)), "dtype": "float32"})


def test_hello_names_the_live_view_and_unknown_envs_get_404_with_a_message(live):
    with connect(live.endpoint) as c:
        assert c.server_info["viewer"] == live.viewer + "/"
    for path in ["/api/envs/999/state", "/api/envs/999/events", "/api/envs/abc/state", "/nowhere"]:
        code, body = get(live.viewer + path)
        assert code == 404 and body["error"], (path, code, body)
    code, body = get(live.viewer + "/api/envs/999/state")
    assert "no env 999" in body["error"]
    assert live.alive()
    req = urllib.request.Request(live.viewer + "/api/envs", method="POST", data=b"x")
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=5)
    assert e.value.code == 405 and "read-only" in json.loads(e.value.read())["error"]


def test_the_live_state_follows_a_client_stepping_an_env(live):
    with connect(live.endpoint) as c:
        h, dt, n_act = make_env(c)
        code, body = get(f"{live.viewer}/api/envs/{h}/state")
        assert code == 200 and body["frame"] is None and body["scene"] is None, body
        envs = get(live.viewer + "/api/envs")[1]["envs"]
        assert {"env": h, "mode": "cpg", "episode": False, "t": None} in envs
        c.request({"cmd": "reset", "env": h, "seed": 0})
        first = get(f"{live.viewer}/api/envs/{h}/state")[1]
        assert first["frame"]["t"] == 0 and len(first["scene"]["links"]) == 19
        step(c, h, n_act, 20)
        later = get(f"{live.viewer}/api/envs/{h}/state")[1]["frame"]
        assert later["t"] == pytest.approx(20 * dt)
        assert later["poses"] != first["frame"]["poses"] and later["cpg"] != first["frame"]["cpg"]
        # The same as the client's own snapshot request.
        mine = c.request({"cmd": "snapshot", "env": h})
        assert mine["snapshot"]["t"] == later["t"] and mine["scene"] is None
        c.request({"cmd": "close", "env": h})
    assert get(f"{live.viewer}/api/envs/{h}/state")[0] == 404


def read_events(resp, until, timeout=10.0):
    """Server-sent events from `resp` as (event, data) until `until(events)` holds."""
    events, event, deadline = [], None, time.monotonic() + timeout
    while not until(events):
        assert time.monotonic() < deadline, events
        line = resp.readline().decode().rstrip("\n")
        if line.startswith("event: "):
            event = line[7:]
        elif line.startswith("data: "):
            events.append((event, json.loads(line[6:])))
    return events


def test_the_event_stream_sends_the_scene_then_frames_that_follow_the_steps_then_gone(live):
    with connect(live.endpoint) as c:
        h, dt, n_act = make_env(c)
        resp = urllib.request.urlopen(f"{live.viewer}/api/envs/{h}/events", timeout=10)
        assert resp.headers["Content-Type"] == "text/event-stream"
        ev = read_events(resp, lambda e: len(e) >= 1)
        assert ev[0][0] == "waiting"
        c.request({"cmd": "reset", "env": h, "seed": 0})
        ev = read_events(resp, lambda e: any(k == "frame" for k, _ in e))
        assert [k for k, _ in ev][:2] == ["scene", "frame"] and ev[1][1]["t"] == 0
        step(c, h, n_act, 10)
        ev = read_events(resp, lambda e: any(k == "frame" and d["t"] == pytest.approx(10 * dt) for k, d in e))
        c.request({"cmd": "close", "env": h})
        ev = read_events(resp, lambda e: any(k == "gone" for k, _ in e))
        assert "closed" in ev[-1][1]["message"]


def test_the_live_page_in_chromium_follows_the_env(browser, live):
    with connect(live.endpoint) as c:
        h, dt, n_act = make_env(c)
        c.request({"cmd": "reset", "env": h, "seed": 0})
        p = Page(browser, f"{live.viewer}/?env={h}")
        try:
            p.page.wait_for_function("cpggymViewer.frames > 0 && cpggymViewer.env === %d" % h, timeout=20000)
            x0 = p.eval("cpggymViewer.torso()")
            step(c, h, n_act, 40)
            p.page.wait_for_function("Math.abs(cpggymViewer.time - %r) < 1e-9" % (40 * dt), timeout=20000)
            assert p.eval("cpggymViewer.torso()") != x0
            assert p.errors == [], p.errors
        finally:
            p.close()
        c.request({"cmd": "close", "env": h})


def test_off_loopback_the_live_view_needs_the_token():
    port = free_port()
    # Listening on every address (with the token) but asked only over loopback.
    s = RunningServer("--viewer", f"0.0.0.0:{port}", "--token", "s3cret")
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                code, body = get(f"http://127.0.0.1:{port}/api/envs", timeout=1)
                break
            except OSError:
                assert time.monotonic() < deadline
                time.sleep(0.05)
        assert code == 401 and "token" in body["error"]
        assert get(f"http://127.0.0.1:{port}/api/envs?token=s3cret")[0] == 200
        assert get(f"http://127.0.0.1:{port}/api/envs?token=wrong")[0] == 401
    finally:
        s.stop()
    r = subprocess.run([server_binary(), "serve", "--bind", f"tcp://127.0.0.1:{free_port()}", "--viewer", f"0.0.0.0:{port}"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode != 0 and "without an access credential" in r.stderr


def test_human_render_mode_points_to_the_live_view(capfd):
    import cpggym
    env = cpggym.BioloidCPGEnv(render_mode="human", dof=8, support="arm", episode_seconds=0.5)
    try:
        assert "human" in env.metadata["render_modes"]
        assert env.viewer_url.startswith("http://127.0.0.1:") and env.viewer_url.endswith(f"?env={env._handle}")
        assert env.viewer_url in capfd.readouterr().err
        env.reset(seed=0)
        env.step(env.action_space.sample())
        assert env.render() is None
        url = env.viewer_url.split("?")[0]
        code, body = get(f"{url}api/envs/{env._handle}/state")
        assert code == 200 and body["frame"]["t"] > 0
    finally:
        env.close()


def test_a_policy_episode_is_recorded_and_goes_on_a_page_beside_the_gait(tmp_path, browser):
    import cpggym
    from cpggym.viewer import record_episode, write_replay
    env = cpggym.BioloidCPGEnv(dof=8, support="arm", episode_seconds=1.0)
    try:
        steps = round(1.0 / env.dt)
        track = record_episode(env, lambda obs: np.zeros(env.action_space.shape, np.float32), "zero policy",
                               hz=0.5 / env.dt)
    finally:
        env.close()
    # Every other control period of 1 s, and the state after the reset.
    assert len(track["frames"]) == steps // 2 + 1 and track["frames"][-1]["t"] == pytest.approx(1.0)
    f = write_replay(tmp_path / "policy.json", [track])
    p = page_with(browser, tmp_path, "both.html", f)
    try:
        names = p.eval("Array.from(document.querySelectorAll('#tracks li')).map(li => li.textContent)")
        assert names[1].startswith("zero policy (ghost): "), names
        assert p.errors == [], p.errors
    finally:
        p.close()
