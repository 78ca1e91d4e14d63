"""Issue 21: the studio server's life cycle under hostile pages: a page that closes while its request runs
(cancelled, not counted by the health endpoint) and SIGTERM stopping the server within a second, even with a
request that never returns. The server runs in a child process (`cgp studio`), its page request replaced by
one that runs until cancelled."""
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import urllib.request

import pytest

pytest.importorskip("starlette", reason="the studio needs starlette (pip install 'cgp[studio]')")
pytest.importorskip("uvicorn", reason="the studio needs uvicorn (pip install 'cgp[studio]')")
pytest.importorskip("websockets", reason="the test client needs websockets")

from cgp.studio.protocol import unpack  # noqa: E402

# the pages are opened without a `with` block (they outlive the helper that opens them)
pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used as a context manager:DeprecationWarning")

SERVER = textwrap.dedent("""
    import sys, time, pathlib
    from cgp.studio.session import StudioSession
    marker = pathlib.Path(sys.argv[2])

    def endless_apply(self, msg, progress=None):  # a request that only ends when cancelled
        marker.write_text("running")
        try:
            while True:
                progress("working", 0.0)
                time.sleep(0.02) if msg.get("report", True) else time.sleep(3600)
        finally:
            marker.write_text("stopped")
    StudioSession.op_apply = endless_apply
    from cgp.cli import main
    sys.exit(main(["studio", "--port", sys.argv[1], "--folder", str(marker.parent)]))
    """)


def _port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture
def studio(tmp_path):
    port = _port()
    marker = tmp_path / "state.txt"
    proc = subprocess.Popen([sys.executable, "-W", "ignore", "-c", SERVER, str(port), str(marker)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith(f"cgp studio: http://127.0.0.1:{port}/"), (line, proc.stderr.read())
    yield {"proc": proc, "port": port, "marker": marker, "url": f"http://127.0.0.1:{port}"}
    if proc.poll() is None:
        proc.kill()
    proc.wait(10)


def _health(studio):
    return json.loads(urllib.request.urlopen(studio["url"] + "/api/health", timeout=10).read())["sessions"]


def _wait(cond, seconds=10.0):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def _open_page(studio):
    from websockets.sync.client import connect
    ws = connect(f"ws://127.0.0.1:{studio['port']}/ws", origin=studio["url"], open_timeout=30)
    ws.send(json.dumps({"id": 1, "op": "state"}))
    header, _ = unpack(ws.recv(timeout=60))
    assert header["id"] == 1
    return ws


def test_closed_page_is_cancelled_and_not_counted(studio):
    ws = _open_page(studio)
    assert _health(studio) == 1
    ws.send(json.dumps({"id": 2, "op": "apply"}))
    assert _wait(lambda: studio["marker"].exists() and studio["marker"].read_text() == "running")
    ws.close()
    assert _wait(lambda: _health(studio) == 0, 5), "the closed page is still counted"
    assert _wait(lambda: studio["marker"].read_text() == "stopped", 5), "the closed page's work kept running"
    # the server still serves new pages
    ws2 = _open_page(studio)
    assert _health(studio) == 1
    ws2.close()


@pytest.mark.parametrize("busy", [None, "reporting", "silent"])
def test_sigterm_stops_the_server_within_a_second(studio, busy):
    ws = None
    if busy:
        ws = _open_page(studio)
        ws.send(json.dumps({"id": 2, "op": "apply", "report": busy == "reporting"}))
        assert _wait(lambda: studio["marker"].exists() and studio["marker"].read_text() == "running")
    proc = studio["proc"]
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        pytest.fail("the studio did not stop within 5 s of SIGTERM")
    elapsed = time.monotonic() - t0
    assert elapsed < 1.0, f"the studio took {elapsed:.2f} s to stop after SIGTERM"
    assert proc.returncode in (0, -signal.SIGTERM, 128 + signal.SIGTERM), proc.stderr.read()
    if ws is not None:
        ws.close()


@pytest.mark.parametrize("rid", ["NaN", "Infinity", "[1, -Infinity]"])
def test_request_id_that_is_not_json_gets_an_error_and_the_page_stays(studio, rid):
    """Python's JSON reader takes NaN and Infinity, but the reply echoing such an id could not be written
    (the wire's JSON has none), and neither could its error reply: the page got no answer and its connection
    died. The id is refused with an error naming it (id null) and the page goes on."""
    ws = _open_page(studio)
    try:
        ws.send('{"id": %s, "op": "state"}' % rid)
        header, _ = unpack(ws.recv(timeout=30))
        assert header["id"] is None and "id must be" in header["error"]
        ws.send(json.dumps({"id": 2, "op": "state"}))
        header, _ = unpack(ws.recv(timeout=30))
        assert header["id"] == 2 and header["op"] == "state"
    finally:
        ws.close()
