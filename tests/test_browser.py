"""``telehaptic view --web`` opened in a real browser: Debian's Chromium driven by Playwright.

A 2 s case 3 recording is served by ``telehaptic view --web`` on free ports; the page is
opened in headless Chromium (the system browser, ``/usr/bin/chromium``: Playwright never
downloads one) with its default graphics, which on a machine without a GPU is software
WebGL. The tests check what a user would see: that the viewer did not panic, that the
recording it shows is ours (its application id), and that the 3D view of the case frames
the scene: not blank, both devices and the whole curve in the picture, no link filling it.
The servers are stopped at the end and no process of theirs is left running.

Skipped, with one line saying why, where there is no Chromium or no Playwright
(``.ci/run`` installs Chromium from Debian's packages where it can). With
``TELEHAPTIC_SCREENSHOT_DIR`` set, the screenshots are kept there
(``scripts/make_readme_images.py`` uses this for the README's picture).
"""

from __future__ import annotations

import base64
import colorsys
import io
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from procs import processes_naming
from rerun.chunk import RrdReader

from telehaptic_mj.engine.loop import simulate
from telehaptic_mj.experiments.cases import case_config
from telehaptic_mj.outputs import recording, viewer
from telehaptic_mj.outputs.recording import frames

CHROMIUM = "/usr/bin/chromium"
playwright_api = pytest.importorskip(
    "playwright.sync_api", reason="Playwright is not installed (pip install '.[test]')"
)
if not os.access(CHROMIUM, os.X_OK):
    pytest.skip(
        f"no browser test: {CHROMIUM} is missing (apt-get install chromium)",
        allow_module_level=True,
    )

# Chromium's own background connections (updates, sync, safe browsing, QUIC probes) are
# refused by a closed network and slow its start; the page itself is on 127.0.0.1. As root
# (CI) Chromium refuses to start without --no-sandbox. No graphics flag: the browser's
# defaults give Rerun software WebGL; forcing WebGPU on the software adapter crashes it.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
VIEWPORT = {"width": 1400, "height": 800}
LOAD_TIMEOUT = 120.0 * max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))
"""[s] How long the viewer may take to load and draw before the test calls it broken: the
viewer's WebAssembly and Chromium's software WebGL share the cores with whatever else runs
(the suite's other worker, at least), and took more than 40 s beside it; longer still in
proportion to the load per core. A deadline, not a claim about the viewer's speed: on an
idle machine the page loads in a few seconds."""
SERVER_NICE = 19
"""The niceness ``telehaptic view --web`` runs at here (the lowest priority; see ``served``)."""
POLL_MS = 1000
"""[ms] Pause between two looks at what the viewer holds: each look has the viewer write its
whole store out (``save_recording``), work its one thread does instead of loading."""
DURATION = 2.0
"""[s] Length of the recorded run: the trainer in contact with the curve, about 150 mm of
path traced."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _group_members(pgid: int) -> list[int]:
    """Processes of process group ``pgid`` that still run (zombies excluded: they hold no
    resources, and this machine's init may not reap the ones it inherits), from /proc."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # Fields after the command name (which may hold spaces): state, ppid, pgrp, ...
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(entry.name))
    return out


def _listening_addresses(port: int) -> set[str]:
    """Local addresses of the sockets listening on TCP ``port`` (IPv4 dotted, IPv6 in the
    kernel's hex), from /proc/net/tcp and tcp6."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, hex_port = local.rsplit(":", 1)
            if state != "0A" or int(hex_port, 16) != port:  # 0A: LISTEN
                continue
            if len(addr) == 8:  # IPv4, little-endian
                out.add(socket.inet_ntoa(bytes.fromhex(addr)[::-1]))
            else:
                out.add(addr)
    return out


def _wait_listening(port: int, proc: subprocess.Popen, timeout: float) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"telehaptic view exited with {proc.returncode} before serving")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"nothing listens on port {port} after {timeout:g} s")


def _hue_mask(img: np.ndarray, rgb: tuple[int, int, int], tol_deg: float = 14.0,
              min_sat: float = 0.35, min_chroma: float = 0.12) -> np.ndarray:
    """Pixels of ``img`` (h, w, 3) uint8 with ``rgb``'s hue (within ``tol_deg``) and a clear
    saturation: the same colour under the viewer's shading, which changes the brightness
    of a surface but not its hue. A plot's one-pixel lines, blended with the white behind
    them, keep their hue at a lower saturation and chroma (``min_sat``, ``min_chroma``)."""
    x = img.astype(float) / 255.0
    mx, mn = x.max(axis=-1), x.min(axis=-1)
    chroma = mx - mn
    safe = np.where(chroma > 0, chroma, 1.0)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    hue = 60.0 * np.where(
        mx == r,
        ((g - b) / safe) % 6.0,
        np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0),
    )
    sat = np.where(mx > 0, chroma / np.where(mx > 0, mx, 1.0), 0.0)
    target = 360.0 * colorsys.rgb_to_hsv(*(c / 255.0 for c in rgb))[0]
    d = np.abs((hue - target + 180.0) % 360.0 - 180.0)
    return (d < tol_deg) & (sat > min_sat) & (chroma > min_chroma)


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory):
    """A case 3 recording served by ``telehaptic view --web`` on free ports: (the line the
    command prints first, process, recording path, its rows per entity). The servers are
    stopped afterwards."""
    folder = tmp_path_factory.mktemp("browser")
    path = folder / "case3.rrd"
    recording.record_run(simulate(case_config("3", duration=DURATION)), path, "3", strict=True)
    port, grpc = _free_port(), _free_port()
    # BROWSER=true: Rerun would otherwise start the system browser itself.
    env = {**os.environ, "BROWSER": "true"}
    # At the lowest priority: Rerun's server (rerun-sdk 0.41) keeps a core busy while it
    # serves, idle or not, which the browser drawing the page and the suite's other worker
    # need; it sends one recording of a few MB, and gets the CPU when nothing else wants it.
    cmd = ["nice", "-n", str(SERVER_NICE), sys.executable, "-m", "telehaptic_mj", "view",
           str(path), "--web", "--port", str(port), "--grpc-port", str(grpc)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True)
    try:
        first = proc.stdout.readline()
        _wait_listening(port, proc, LOAD_TIMEOUT)
        _wait_listening(grpc, proc, LOAD_TIMEOUT)
        yield first, proc, path, _rows_by_entity(path)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        proc.stdout.close()


@pytest.fixture(scope="module")
def page_seen(served, tmp_path_factory: pytest.TempPathFactory):
    """The page opened in Chromium once the recording has loaded: (console lines,
    panicked, bytes of the recording the viewer shows, screenshot of the 3D view as
    (h, w, 3) uint8, profile folder)."""
    first, proc, _, served_rows = served
    url = viewer.web_viewer_url(*_ports(first))
    profile = tmp_path_factory.mktemp("chromium-profile")
    console: list[str] = []
    keep = os.environ.get("TELEHAPTIC_SCREENSHOT_DIR")
    with playwright_api.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
            viewport=VIEWPORT,
        )
        try:
            page = ctx.new_page()
            page.on("console", lambda m: console.append(f"{m.type}: {m.text}"))
            page.on("pageerror", lambda e: console.append(f"pageerror: {e}"))
            page.goto(url)
            page.wait_for_function("() => window._handle !== undefined",
                                   timeout=1e3 * LOAD_TIMEOUT)
            rrd = _wait_for_recording(page, served_rows, profile)
            if keep:
                page.wait_for_timeout(1500)
                page.screenshot(path=str(Path(keep) / "viewer.png"),
                                timeout=1e3 * LOAD_TIMEOUT)
            # The blueprint's own layout (its side panels and time panel collapsed): the 3D
            # view is the left two fifths of the page, the plots the rest.
            # Software WebGL on loaded cores may take a while to draw the laid-out page:
            # screenshots until the 3D view has been drawn, or the time is up.
            end = time.monotonic() + LOAD_TIMEOUT
            while True:
                page.wait_for_timeout(2500)
                img = _decode(page.screenshot(timeout=1e3 * LOAD_TIMEOUT))
                if _drawn(_scene_region(img)) or time.monotonic() > end:
                    break
            panicked = bool(page.evaluate("window._handle.has_panicked()"))
        finally:
            ctx.close()
    if keep:
        mpimg.imsave(Path(keep) / "viewer_3d.png", img)
    return console, panicked, rrd, img, profile


def _decode(png: bytes) -> np.ndarray:
    """A PNG screenshot as (h, w, 3) uint8."""
    img = mpimg.imread(io.BytesIO(png), format="png")
    return np.rint(255 * img[..., :3]).astype(np.uint8)


def _drawn(region: np.ndarray) -> bool:
    """Whether a view shows something: a blank or uniformly cleared view has one colour;
    a scene with its grid and shading a spread of grey levels and many distinct colours."""
    return bool(region.std() > 8.0 and len(np.unique(region.reshape(-1, 3), axis=0)) > 200)


def _ports(first_line: str) -> tuple[int, int]:
    """(web port, gRPC port) from the address ``telehaptic view --web`` prints."""
    from urllib.parse import parse_qs, unquote, urlparse

    url = first_line.split(" at ", 1)[1].split()[0]
    u = urlparse(url)
    data = urlparse(unquote(parse_qs(u.query)["url"][0]))
    return int(u.port), int(data.port)


def _rows_by_entity(rrd: Path) -> Counter[str]:
    """Rows logged on a timeline per entity path in the recording file ``rrd`` (its
    recording, not its blueprint; static data left out: the viewer keeps only the last of
    it)."""
    rows: Counter[str] = Counter()
    for chunk in RrdReader(rrd).stream().to_chunks():
        if not chunk.is_static:
            rows[str(chunk.entity_path)] += chunk.num_rows
    return rows


SAVE_RECORDING = """() => { try { const b = window._handle.save_recording();
    let s = ''; for (let i = 0; i < b.length; i += 32768)
      s += String.fromCharCode.apply(null, b.subarray(i, i + 32768));
    return btoa(s); } catch (e) { return null; } }"""
"""The recording the viewer holds, written out by the viewer (``WebHandle.save_recording``,
which throws before a recording is open), as base64."""


def _wait_for_recording(page, served: Counter[str], scratch: Path) -> bytes:
    """The recording the viewer shows, once it holds every row of every entity of the
    served file (``served``, :func:`_rows_by_entity`): the viewer's own store is the signal
    that the stream is in, not a pause in its growth, which a loaded machine makes too."""
    end = time.monotonic() + LOAD_TIMEOUT
    held: Counter[str] = Counter()
    saved = scratch / "held.rrd"
    while time.monotonic() < end:
        b64 = page.evaluate(SAVE_RECORDING)
        if b64:
            data = base64.b64decode(b64)
            saved.write_bytes(data)
            held = _rows_by_entity(saved)
            if held == served:
                return data
            assert held <= served, f"the viewer holds rows the file has not: {held - served}"
        page.wait_for_timeout(POLL_MS)
    missing = served - held
    raise AssertionError(f"the viewer did not finish loading the recording in {LOAD_TIMEOUT} s: "
                         f"{sum(missing.values())} rows of {len(missing)} entities missing")


def _scene_region(img: np.ndarray) -> np.ndarray:
    """The case tab's 3D view: the left two fifths of the viewport (the tab's column shares
    are 2:3), below the top bar and the view's title, inside its border."""
    h, w, _ = img.shape
    # Below the view's title (at 1400 x 800 it starts 60 px down), above the collapsed time
    # panel (its bar is the last 30 px).
    return img[int(0.12 * h) : int(0.955 * h), int(0.01 * w) : int(0.39 * w)]


# ------------------------------------------------------------------------------ the server


def test_view_web_prints_its_address_and_listens_on_localhost_only(served) -> None:
    first, proc, *_ = served
    assert first.startswith("telehaptic view: serving "), first
    port, grpc = _ports(first)
    for p in (port, grpc):
        assert _listening_addresses(p) == {"127.0.0.1"}, p
    assert proc.poll() is None


# ------------------------------------------------------------------------------ the page


def test_viewer_loads_without_a_panic(page_seen) -> None:
    console, panicked, *_ = page_seen
    assert not panicked
    bad = [line for line in console if "panicked" in line or line.startswith("pageerror")]
    assert not bad, bad[:3]


def test_viewer_shows_our_recording_by_its_application_id(page_seen, served) -> None:
    _, _, rrd, _, profile = page_seen
    shown = profile / "shown.rrd"
    shown.write_bytes(rrd)
    entries = RrdReader(shown).recordings()
    assert [e.application_id for e in entries] == [frames.APPLICATION_ID]
    ours = RrdReader(served[2]).recordings()[0]
    assert entries[0].recording_id == ours.recording_id
    entities = {c.entity_path for c in RrdReader(shown).stream().to_chunks()}
    assert {"/case3/scene/curve", "/case3/scene/slave/forearm_link"} <= entities


def test_3d_view_is_not_blank(page_seen) -> None:
    assert _drawn(_scene_region(page_seen[3]))


def _extent(mask: np.ndarray) -> tuple[int, int, int, int]:
    rows, cols = np.nonzero(mask)
    return int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max())


def test_3d_view_frames_both_devices_and_the_whole_curve(page_seen) -> None:
    img = _scene_region(page_seen[3])
    h, w, _ = img.shape
    curve = _hue_mask(img, frames.CURVE_RGB)
    master = _hue_mask(img, frames.ROLE_RGB["master"])
    slave = _hue_mask(img, frames.ROLE_RGB["slave"])
    # Present: the curve's 39 spheres of 4 mm and the links are each many pixels.
    for name, mask in (("curve", curve), ("master", master), ("slave", slave)):
        assert mask.sum() > 150, f"{name}: {mask.sum()} pixels of its colour in the 3D view"
    # Not dominated: the eye outside the links sees each device as a fraction of the view
    # (an eye inside a link sees it fill most of the picture).
    for name, mask in (("master", master), ("slave", slave)):
        assert mask.mean() < 0.25, f"{name} covers {100 * mask.mean():.0f} % of the 3D view"
    # In sight: nothing of the curve or the devices touches the view's edges (a margin of
    # 1 % of the view), so none is cut off.
    margin_r, margin_c = int(0.01 * h) + 1, int(0.01 * w) + 1
    for name, mask in (("curve", curve), ("master", master), ("slave", slave)):
        r0, r1, c0, c1 = _extent(mask)
        assert r0 > margin_r and c0 > margin_c, f"{name} cut off at the top/left"
        assert r1 < h - margin_r and c1 < w - margin_c, f"{name} cut off at the bottom/right"


def test_3d_view_fills_the_view_with_the_scene(page_seen) -> None:
    """The devices and the curve together span most of the 3D view in one direction at
    least, and sit near its middle (not a small group in one corner)."""
    img = _scene_region(page_seen[3])
    h, w, _ = img.shape
    seen = (_hue_mask(img, frames.CURVE_RGB) | _hue_mask(img, frames.ROLE_RGB["master"])
            | _hue_mask(img, frames.ROLE_RGB["slave"]))
    r0, r1, c0, c1 = _extent(seen)
    assert max((r1 - r0) / h, (c1 - c0) / w) > 0.75, ((r1 - r0) / h, (c1 - c0) / w)
    assert abs(0.5 * (r0 + r1) / h - 0.5) < 0.15 and abs(0.5 * (c0 + c1) / w - 0.5) < 0.15


def _row_runs(rows: np.ndarray, gap: int = 12) -> list[tuple[int, int]]:
    """Runs of the sorted row indices ``rows``, split where more than ``gap`` rows pass
    without one: (first, last) each."""
    runs: list[tuple[int, int]] = []
    for r in rows:
        if runs and r - runs[-1][1] <= gap:
            runs[-1] = (runs[-1][0], int(r))
        else:
            runs.append((int(r), int(r)))
    return runs


def test_angle_plots_are_at_least_150_px_tall_without_a_legend_over_them(page_seen,
                                                                         served) -> None:
    """The angles tab (the right three fifths, opened first): the lines of each θ difference panel
    (reference − slave in the case's colour, sensed − true in brown), which the plot's
    automatic range stretches from its bottom to its top, span at least 150 px; the
    blueprint hides the angle plots' legends (Rerun draws one over the data) and their
    titles name the colours instead."""
    img = page_seen[3]
    h, w, _ = img.shape
    column = img[:, int(0.7 * w) :]  # the difference panels (grey text matches no hue)
    lines = (_hue_mask(column, frames.case_rgb("3", 0), min_sat=0.12, min_chroma=0.06)
             | _hue_mask(column, frames.SENSED_RGB, min_sat=0.12, min_chroma=0.06))
    rows = np.flatnonzero(lines.sum(axis=1) > 0)
    runs = [r for r in _row_runs(rows) if r[1] - r[0] > 20]
    assert len(runs) == 3, runs
    heights = [b - a + 1 for a, b in runs]
    assert min(heights) >= 150, heights
    reader = RrdReader(served[2])
    visible = []
    names = []
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        batch = chunk.to_record_batch()
        for col in batch.schema.names:
            if col.startswith("PlotLegend:visible"):
                visible += [v for v in batch.column(col).to_pylist() if v is not None]
            if col == "ViewBlueprint:display_name":
                names += [v for v in batch.column(col).to_pylist() if v]
    flat = [v[0] if isinstance(v, list) else v for v in visible]
    assert flat.count(False) == 6, flat  # the six angle plots
    titles = [n[0] if isinstance(n, list) else n for n in names]
    assert sum("orange" in t and "brown" in t for t in titles) == 3, titles


def test_the_3d_scene_has_no_labels_and_its_force_arrows_are_seen(served) -> None:
    """No 3D entity carries a label (both tips start at one point, where labels would pile
    up); the contact-force arrows, projected through the eye the view opens with, are
    tens of pixels long at the page's size, and the view's title states their scale."""
    path = served[2]
    chunks = RrdReader(path).stream().to_chunks()
    scene = [c for c in chunks if str(c.entity_path).startswith("/case3/scene")]
    labelled = {str(c.entity_path) for c in scene
                for col in c.to_record_batch().schema.names if "labels" in col.lower()}
    assert labelled == set()
    reader = RrdReader(path)
    eye, target, names = None, None, []
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        batch = chunk.to_record_batch()
        cols = batch.schema.names
        if "EyeControls3D:position" in cols:
            eye = np.array([v for v in batch.column("EyeControls3D:position").to_pylist()
                            if v][0]).ravel()
            target = np.array([v for v in batch.column("EyeControls3D:look_target").to_pylist()
                               if v][0]).ravel()
        if "ViewBlueprint:display_name" in cols:
            names += [v for v in batch.column("ViewBlueprint:display_name").to_pylist() if v]
    scale = f"{round(1e3 * frames.FORCE_ARROW_SCALE)} mm per N"
    assert any(scale in (n[0] if isinstance(n, list) else n) for n in names), names
    arrows = [c for c in scene if "contact_force" in str(c.entity_path)]
    batch = arrows[0].to_record_batch()
    origins = np.array([p for row in batch.column("Arrows3D:origins").to_pylist() if row
                        for p in row])
    vectors = np.array([p for row in batch.column("Arrows3D:vectors").to_pylist() if row
                        for p in row])
    forward, right, up = frames.eye_frame((eye - target) / np.linalg.norm(eye - target))
    _, ty = frames.view_tangents()
    view_h = 0.8 * VIEWPORT["height"]  # the 3D view's height in the page, at least

    def project(p: np.ndarray) -> np.ndarray:
        r = p - eye
        return np.stack([r @ right, r @ up], axis=-1) / (r @ forward)[:, None] / ty

    pixels = 0.5 * view_h * np.linalg.norm(project(origins + vectors) - project(origins), axis=1)
    assert np.median(pixels) > 15.0, np.median(pixels)


def test_servers_stop_and_leave_no_process(served, page_seen) -> None:
    first, proc, *_ = served
    profile = page_seen[4]
    assert proc.poll() is None
    port, _ = _ports(first)
    os.killpg(proc.pid, signal.SIGINT)
    proc.wait(timeout=15)
    deadline = time.monotonic() + 10
    while _group_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _group_members(proc.pid) == []
    assert processes_naming(profile) == []
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0
