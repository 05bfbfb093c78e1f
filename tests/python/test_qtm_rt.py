"""`primas record --live` served over the Qualisys real-time protocol, read by `qtm-rt`,
Qualisys' own Python client (a program nobody here wrote)."""

import asyncio
import csv
import json
import math
import shutil
import socket
import subprocess
import time

import pytest

from primas_cli import primas_binary


def start_live_recording(primas, tmp_path, frames, extra=()):
    """The virtual box on a pty and `record --live` on it with a QTM RT server on a free
    port; returns (box, recorder, host, port). The caller kills the box."""
    box = subprocess.Popen(
        [primas, "simulate", "--pty", "--scene", "walk", "--frames", str(frames), "--truth", str(tmp_path / "truth")],
        stdout=subprocess.PIPE, text=True)
    port = next(w for w in box.stdout.readline().split() if w.startswith("/dev/")).rstrip(":")
    recorder = subprocess.Popen(
        [primas, "record", "--port", port, "--frames", str(frames), "--out", str(tmp_path / "live.mcap"),
         "--cameras", str(tmp_path / "truth/true-cameras.json"), "--live", "--qtm", "127.0.0.1:0", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = recorder.stdout.readline()
    if "listening on" not in line:
        box.kill()
        box.wait()
    assert "listening on" in line, line + recorder.stderr.read()
    host, qtm_port = line.split()[-1].rsplit(":", 1)
    return box, recorder, host, qtm_port


def test_qtm_rt_client_receives_what_the_log_holds(tmp_path):
    qtm_rt = pytest.importorskip("qtm_rt")
    primas = primas_binary()
    box, recorder, host, qtm_port = start_live_recording(primas, tmp_path, 500)
    try:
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


def test_live_video_streams_through_detect_to_qtm_rt(tmp_path):
    """Six cameras' footage streamed over UDP by ffmpeg in real time (`-re`), detected live by
    `primas detect --live`, reconstructed and served to `qtm-rt`: what the client receives is
    what the log holds, and every frame is stored."""
    qtm_rt = pytest.importorskip("qtm_rt")
    if shutil.which("ffmpeg") is None:
        pytest.skip("ffmpeg is not installed (apt-get install ffmpeg)")
    primas = primas_binary()
    frames = 300
    said = subprocess.run([primas, "simulate", "--scene", "walk", "--frames", str(frames), "--images", str(tmp_path),
                           "--image-format", "ffv1", "--truth", str(tmp_path / "truth")],
                          check=True, capture_output=True, text=True).stdout
    floor = said.split("ring floor ")[1].split(",")[0]
    # H.264 over MPEG-TS, as IP cameras send it; lossless (-qp 0) keeps the grey levels.
    for c in range(6):
        subprocess.run(["ffmpeg", "-v", "error", "-y", "-i", str(tmp_path / f"cam{c}.mkv"), "-c:v", "libx264",
                        "-qp", "0", "-preset", "ultrafast", "-pix_fmt", "yuv420p", "-g", "20", "-f", "mpegts",
                        str(tmp_path / f"cam{c}.ts")], check=True)
    ports = []
    for _ in range(6):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    args = [primas, "detect", "--threshold", "60", "--floor", floor, "--cameras", str(tmp_path / "truth/true-cameras.json"),
            "--live", "--qtm", "127.0.0.1:0", "--frames", str(frames), "--out", str(tmp_path / "live.mcap")]
    for p in ports:
        args += ["--camera", f"udp://127.0.0.1:{p}"]
    detect = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sender = None
    try:
        time.sleep(1.5)  # the receivers bind their ports
        sender_args = ["ffmpeg", "-v", "error"]
        for c in range(6):
            # Twice through: a receiver's first half second goes to probing the stream.
            sender_args += ["-re", "-stream_loop", "1", "-i", str(tmp_path / f"cam{c}.ts")]
        for c, p in enumerate(ports):
            sender_args += ["-map", f"{c}:v", "-c", "copy", "-f", "mpegts", f"udp://127.0.0.1:{p}?pkt_size=1316"]
        sender = subprocess.Popen(sender_args)
        line = detect.stdout.readline()
        assert "listening on" in line, line + detect.stderr.read()
        host, qtm_port = line.split()[-1].rsplit(":", 1)
        received = []

        async def client():
            connection = await qtm_rt.connect(host, port=int(qtm_port), version="1.25", timeout=10)
            assert connection is not None, "qtm-rt could not connect"
            await connection.stream_frames(
                components=["3dnolabels"],
                on_packet=lambda p: received.append((p.framenumber, p.get_3d_markers_no_label()[1])))
            await asyncio.sleep(2.0)
            await connection.stream_frames_stop()
            await asyncio.sleep(0.5)
            connection.disconnect()

        asyncio.run(client())
        out, err = detect.communicate(timeout=60)
        assert detect.returncode == 0, err
    finally:
        for p in (detect, sender):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert "live: " in out and "client 127.0.0.1" in out, out
    subprocess.run([primas, "export", str(tmp_path / "live.mcap"), "--format", "csv", "--out", str(tmp_path / "live.csv")],
                   check=True, capture_output=True)
    logged = {}
    with open(tmp_path / "live.csv") as f:
        for row in csv.DictReader(f):
            logged.setdefault(int(row["frame"]), {})[int(row["track"])] = (
                float(row["x_m"]) * 1e3, float(row["y_m"]) * 1e3, float(row["z_m"]) * 1e3)
    assert len(received) > 20, f"only {len(received)} frames streamed"
    compared = 0
    for frame, markers in received:
        in_log = logged.get(frame, {})
        assert len(markers) == len(in_log), frame
        for m in markers:
            assert all(math.isclose(a, b, abs_tol=1e-3) for a, b in zip((m.x, m.y, m.z), in_log[m.id]))
            compared += 1
    assert compared > 20 * 10
    # The cameras' frames were paired at the same moments: the walk's markers triangulate.
    per_frame = sorted(len(m) for m in logged.values())
    print(f"live: {len(received)} frames to qtm-rt, median {per_frame[len(per_frame) // 2]} points a frame")
    assert per_frame[len(per_frame) // 2] >= 15, per_frame
    # Every frame arrived and was stored (loopback loses nothing at this rate).
    info = json.loads(subprocess.run([primas, "info", str(tmp_path / "live.mcap"), "--json"], check=True,
                                     capture_output=True, text=True).stdout)
    assert info["frames"] == frames, info


def quaternion_matrix(x, y, z, w):
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]


def test_qtm_rt_client_receives_named_markers_and_rigid_bodies(tmp_path):
    """`record --live --markerset`: qtm-rt gets labelled 3D by the set's names and the rigid
    bodies as 6D and 6DEuler, and they equal what the log holds."""
    qtm_rt = pytest.importorskip("qtm_rt")
    primas = primas_binary()
    # The marker set, from the first second of a labelled trial of the same scene.
    subprocess.run([primas, "simulate", "--scene", "walk", "--frames", "200", "--out", str(tmp_path / "train.bin"),
                    "--truth", str(tmp_path / "train")], check=True, capture_output=True)
    subprocess.run([primas, "markerset", "create", str(tmp_path / "train/markers.c3d"), "--seconds", "1",
                    "--out", str(tmp_path / "set.json")], check=True, capture_output=True)
    box, recorder, host, qtm_port = start_live_recording(
        primas, tmp_path, 400, ["--markerset", str(tmp_path / "set.json")])
    try:
        received = []

        async def client():
            connection = await qtm_rt.connect(host, port=int(qtm_port), version="1.25", timeout=10)
            assert connection is not None, "qtm-rt could not connect"
            six_d = (await connection.get_parameters(parameters=["6d"])).decode()
            three_d = (await connection.get_parameters(parameters=["3d"])).decode()
            await connection.stream_frames(
                components=["3d", "6d", "6deuler"],
                on_packet=lambda p: received.append(
                    (p.framenumber, p.get_3d_markers()[1], p.get_6d()[1], p.get_6d_euler()[1])))
            await asyncio.sleep(3.0)
            await connection.stream_frames_stop()
            await asyncio.sleep(0.5)
            connection.disconnect()
            return six_d, three_d

        six_d, three_d = asyncio.run(client())
        out, err = recorder.communicate(timeout=60)
        assert recorder.returncode == 0, err
    finally:
        box.kill()
        box.wait()
    names = [part.split("</Name>")[0] for part in three_d.split("<Name>")[1:]]
    bodies = [part.split("</Name>")[0] for part in six_d.split("<Body><Name>")[1:]]
    assert names[:3] == ["LFHD", "RFHD", "LBHD"] and len(names) == 30, names
    assert len(bodies) >= 1 and f"<Bodies>{len(bodies)}</Bodies>" in six_d, six_d
    assert six_d.count("<Point ") >= 3 * len(bodies)

    for fmt in ("csv", "bodies"):
        subprocess.run([primas, "export", str(tmp_path / "live.mcap"), "--format", fmt,
                        "--out", str(tmp_path / f"live-{fmt}.csv")], check=True, capture_output=True)
    named = {}
    with open(tmp_path / "live-csv.csv") as f:
        for row in csv.DictReader(f):
            if row["label"]:
                named.setdefault(int(row["frame"]), {})[row["label"]] = tuple(
                    float(row[k]) * 1e3 for k in ("x_m", "y_m", "z_m"))
    poses = {}
    with open(tmp_path / "live-bodies.csv") as f:
        for row in csv.DictReader(f):
            poses.setdefault(int(row["frame"]), {})[row["body"]] = row
    assert len(received) > 30, f"only {len(received)} frames streamed in 3 s"
    compared_markers = compared_bodies = 0
    for frame, markers, six, euler in received:
        for name, m in zip(names, markers):
            logged = named.get(frame, {}).get(name)
            if logged is None:
                assert math.isnan(m.x), (frame, name)
            else:
                assert all(math.isclose(a, b, abs_tol=1e-3) for a, b in zip((m.x, m.y, m.z), logged))
                compared_markers += 1
        for name, (position, rotation), (position_e, angles) in zip(bodies, six, euler):
            row = poses.get(frame, {}).get(name)
            if row is None:
                assert math.isnan(position.x), (frame, name)
                continue
            expected = [float(row[k]) * 1e3 for k in ("x_m", "y_m", "z_m")]
            for got in ((position.x, position.y, position.z), (position_e.x, position_e.y, position_e.z)):
                assert all(math.isclose(a, b, abs_tol=1e-3) for a, b in zip(got, expected))
            R = quaternion_matrix(*(float(row[k]) for k in ("qx", "qy", "qz", "qw")))
            column_major = [R[r][c] for c in range(3) for r in range(3)]
            assert all(math.isclose(a, b, abs_tol=1e-6) for a, b in zip(rotation.matrix, column_major))
            assert all(math.isclose(a, float(row[k]), abs_tol=1e-4)
                       for a, k in zip((angles.a1, angles.a2, angles.a3), ("rx_deg", "ry_deg", "rz_deg")))
            compared_bodies += 1
    assert compared_markers > 30 * 20 and compared_bodies > 30, (compared_markers, compared_bodies)
