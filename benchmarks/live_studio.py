"""The live view at studio scale: 40 cameras, 4 people with hand markers, 500 Hz over UDP,
`record --live` with 4 QTM RT clients streaming 3D.

The box (`primas simulate --udp --pace 500`) renders the scene's first pass of frames slowly
(its firmware on 2048 x 1088 images, about a second a frame here), then replays its packets
at 500 Hz for the rest: the load is the replays. The recorder prints how long a frame took
from the last byte of its packets read to its points sent to a client (median, p99, max) and
how many frames its live thread skipped; this script adds what the clients received.

The replays go out at up to PACE Hz (500 by default): a box that falls behind its rate (this
machine's two cores are shared by the box, the recorder and the live thread) goes on at what
it can, without bursts. At a slower pace the cores keep up, and the latency is the
pipeline's own rather than a full queue's.

Run: python3 benchmarks/live_studio.py [SCENE_FRAMES REPEATS [PACE]]   (cargo build --release first)
"""
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PRIMAS = os.path.join(ROOT, "target", "release", "primas")
CLIENTS = 4


def free_port(kind):
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def qtm_packet(kind, body):
    return struct.pack("<II", 8 + len(body), kind) + body


def client(port, stop, received, k):
    """A QTM RT client streaming every frame's 3D until told to stop."""
    deadline = time.monotonic() + 600
    while not stop.is_set() and time.monotonic() < deadline:
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=1)
            break
        except OSError:
            time.sleep(0.2)
    else:
        return
    s.settimeout(1)
    try:
        s.recv(4096)
        s.sendall(qtm_packet(1, b"Version 1.25\0"))
        s.recv(4096)
        s.sendall(qtm_packet(1, b"StreamFrames AllFrames 3D\0"))
        while not stop.is_set():
            try:
                data = s.recv(1 << 16)
            except socket.timeout:
                continue
            if not data:
                break
            received[k] += data.count(b"\x03\x00\x00\x00")
    except OSError:
        pass
    finally:
        s.close()


def main():
    scene_frames = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 31
    pace = int(sys.argv[3]) if len(sys.argv) > 3 else 500
    if not os.path.exists(PRIMAS):
        sys.exit(f"{PRIMAS} missing: run `cargo build --release -p primas-host` first")
    work = tempfile.mkdtemp(prefix="primas-live-studio-")
    udp, qtm = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    truth = os.path.join(work, "truth")
    # The truth (and its cameras) first, without a link: the recorder reconstructs with them.
    subprocess.run([PRIMAS, "simulate", "--scene", "walk", "--people", "4", "--hands", "--cameras", "40", "--rings",
                    "2", "--sensor", "modern", "--rate", "500", "--frames", "1", "--out",
                    os.path.join(work, "one.bin"), "--truth", truth], check=True, capture_output=True)
    # The box listens; the recorder sends it its commands (it must be there first).
    box = subprocess.Popen(
        [PRIMAS, "simulate", "--scene", "walk", "--people", "4", "--hands", "--cameras", "40", "--rings", "2",
         "--sensor", "modern", "--rate", "500", "--frames", str(scene_frames), "--repeat", str(repeats), "--udp",
         f"127.0.0.1:{udp}", "--pace", str(pace), "--truth", os.path.join(work, "box-truth")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(1.0)
    start = time.monotonic()
    recorder = subprocess.Popen(
        [PRIMAS, "record", "--udp", f"127.0.0.1:{udp}", "--out", os.path.join(work, "live.mcap"), "--log-format",
         "protobuf", "--no-annotations", "--cameras", os.path.join(truth, "true-cameras.json"), "--live", "--qtm",
         f"127.0.0.1:{qtm}", "--frames", str(scene_frames * repeats)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    stop = threading.Event()
    received = [0] * CLIENTS
    threads = [threading.Thread(target=client, args=(qtm, stop, received, k), daemon=True) for k in range(CLIENTS)]
    for t in threads:
        t.start()
    # The box waits for its host: once the recorder has ended, it is given a minute.
    ended = None
    while box.poll() is None:
        if recorder.poll() is not None:
            ended = ended or time.monotonic()
            if time.monotonic() - ended > 60:
                box.kill()
                break
        time.sleep(0.2)
    box_out, _ = box.communicate()
    took = time.monotonic() - start
    try:
        out, _ = recorder.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        recorder.kill()
        out, _ = recorder.communicate()
    stop.set()
    for t in threads:
        t.join(timeout=3)
    print(box_out.strip())
    print(out.strip())
    print(f"{CLIENTS} clients received {received} data packets; the box ran {took:.0f} s "
          f"({scene_frames} frames rendered, then {scene_frames * (repeats - 1)} replayed at up to {pace} Hz: "
          f"{scene_frames * repeats / took:.0f} frames/s over the run; a box behind its rate goes on from then "
          f"rather than sending its backlog at once)")
    if box.returncode != 0 or recorder.returncode != 0:
        sys.exit(f"the box exited with {box.returncode}, the recorder with {recorder.returncode}")


if __name__ == "__main__":
    main()
