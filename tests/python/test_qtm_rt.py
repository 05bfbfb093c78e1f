"""`primas record --live` served over the Qualisys real-time protocol, read by `qtm-rt`,
Qualisys' own Python client (a program nobody here wrote)."""

import asyncio
import csv
import math
import subprocess
import time

import pytest

from test_c3d_export import primas_binary


def test_qtm_rt_client_receives_what_the_log_holds(tmp_path):
    qtm_rt = pytest.importorskip("qtm_rt")
    primas = primas_binary()
    box = subprocess.Popen(
        [primas, "simulate", "--pty", "--scene", "walk", "--frames", "500", "--truth", str(tmp_path / "truth")],
        stdout=subprocess.PIPE, text=True)
    try:
        port = next(w for w in box.stdout.readline().split() if w.startswith("/dev/")).rstrip(":")
        recorder = subprocess.Popen(
            [primas, "record", "--port", port, "--frames", "500", "--out", str(tmp_path / "live.mcap"),
             "--cameras", str(tmp_path / "truth/true-cameras.json"), "--live", "--qtm", "127.0.0.1:0"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = recorder.stdout.readline()
        assert "listening on" in line, line
        host, qtm_port = line.split()[-1].rsplit(":", 1)

        received = []

        async def client():
            connection = await qtm_rt.connect(host, port=int(qtm_port), version="1.25", timeout=10)
            assert connection is not None, "qtm-rt could not connect"
            general = (await connection.get_parameters(parameters=["general"])).decode()
            assert "<Frequency>100</Frequency>" in general and general.count("<Camera>") == 6
            await connection.stream_frames(
                components=["3d", "3dnolabels"],
                on_packet=lambda p: received.append(
                    (p.framenumber, p.get_3d_markers()[1], p.get_3d_markers_no_label()[1])))
            await asyncio.sleep(3.0)
            await connection.stream_frames_stop()
            # Packets already on the wire would otherwise answer the next request (qtm-rt
            # pairs responses with requests in order); let them arrive and be dropped.
            await asyncio.sleep(0.5)
            labels_xml = (await connection.get_parameters(parameters=["3d"])).decode()
            connection.disconnect()
            return labels_xml

        labels_xml = asyncio.run(client())
        out, err = recorder.communicate(timeout=60)
        assert recorder.returncode == 0, err
        assert "live: " in out and "client 127.0.0.1" in out, out
    finally:
        box.kill()
        box.wait()

    labels = [part.split("</Name>")[0] for part in labels_xml.split("<Name>")[1:]]
    subprocess.run([primas, "export", str(tmp_path / "live.mcap"), "--format", "csv",
                    "--out", str(tmp_path / "live.csv")], check=True, capture_output=True)
    logged = {}
    with open(tmp_path / "live.csv") as f:
        for row in csv.DictReader(f):
            logged.setdefault(int(row["frame"]), {})[int(row["track"])] = (
                float(row["x_m"]) * 1e3, float(row["y_m"]) * 1e3, float(row["z_m"]) * 1e3)

    # The virtual box renders 6 cameras per frame beside the recorder on this machine's 2
    # cores, so it may fall behind its 100 Hz; what counts is that what arrives is right.
    assert len(received) > 30, f"only {len(received)} frames streamed in 3 s"
    compared = 0
    for frame, labelled, unlabelled in received:
        in_log = logged.get(frame, {})
        # 3D without labels: every marker, its id the track id.
        assert len(unlabelled) == len(in_log), frame
        for m in unlabelled:
            assert m.id in in_log, (frame, m.id)
            assert all(math.isclose(a, b, abs_tol=1e-3) for a, b in zip((m.x, m.y, m.z), in_log[m.id]))
            compared += 1
        # Labelled 3D: slot k is label k; NaN where that track is not seen.
        for k, m in enumerate(labelled):
            track = int(labels[k][1:])
            if math.isnan(m.x):
                assert track not in in_log
            else:
                assert all(math.isclose(a, b, abs_tol=1e-3) for a, b in zip((m.x, m.y, m.z), in_log[track]))
    assert compared > 30 * 10
