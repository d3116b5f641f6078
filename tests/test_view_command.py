"""``skelfuse view`` as a command: one ``viewer: URL`` line on stdout once the page is
served on 127.0.0.1, SIGTERM ends it with status 0, and bad input (a missing file, a port
that is taken, a fused result that is not one) is one line and exit status 2."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")

from skelfuse.commands.main import main


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from skelfuse.io.native import write_native
    from skelfuse.sim.simulate import simulate

    path = tmp_path_factory.mktemp("view") / "rig.skf"
    write_native(simulate("cmu_131_01", "front-3", seed=0).recording, path)
    return path


def _serve(*args):
    process = subprocess.Popen([sys.executable, "-m", "skelfuse", "view", *map(str, args)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = process.stdout.readline().strip()  # the first line, once the page is served
    return process, line


def test_view_prints_its_address_serves_the_page_and_ends_on_sigterm(recording, tmp_path):
    fused = tmp_path / "fused.csv"
    assert main(["fuse", str(recording), "-o", str(fused)]) == 0
    for extra in ((), ("--fused", fused)):
        process, line = _serve(recording, *extra)
        try:
            assert line.startswith("viewer: http://127.0.0.1:") and line.endswith("/"), line
            with urllib.request.urlopen(line.split()[1], timeout=10) as response:
                assert response.status == 200
                assert b"<html" in response.read(4096).lower()
            sent = time.monotonic()
            process.send_signal(signal.SIGTERM)
            assert process.wait(10) == 0
            assert time.monotonic() - sent < 5
            rest = process.stdout.read()
            assert rest.strip() == "", f"more than one line on stdout: {rest!r}"
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()


def test_bad_input_is_one_line_and_status_2(recording, tmp_path, capsys):
    assert main(["view", str(tmp_path / "missing.skf")]) == 2
    assert "missing.skf" in capsys.readouterr().err
    not_fused = tmp_path / "notes.csv"
    not_fused.write_text("a,b\n1,2\n")
    assert main(["view", str(recording), "--fused", str(not_fused)]) == 2
    error = capsys.readouterr().err.strip()
    assert "notes.csv" in error and len(error.splitlines()) == 1
    assert main(["view", str(recording), "--screenshots", str(tmp_path / "nowhere")]) == 2
    error = capsys.readouterr().err.strip()
    assert "nowhere" in error and "--screenshots" in error
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["view", str(recording), "--port", str(port)]) == 2
        error = capsys.readouterr().err.strip()
        assert f"--port {port}: cannot serve there" in error and len(error.splitlines()) == 1
