#!/usr/bin/env python3
"""The soak run: an hour of the virtual box (6 cameras x 30 markers at 100 Hz, 360,000
frames) through a pseudo-terminal at full speed into `primas record --reconnect --live`,
with bursts of corrupted packets, the port vanishing and coming back, and QTM RT clients
joining, streaming, stalling and leaving all the while. Then `reconstruct` and `export` of
the hour's log, against the same on a one-minute log.

Checks (any failure exits 1): no panic, no hang (a watchdog), resident memory flat (within
5 % from 10 % of the run to its end, the run measured in the link's bytes the recorder has
read, i.e. in frames: the box renders its first pass of the scene slowly, so 10 % of the
wall time falls about 1 % into the frames), every counter of the box stored, every frame the
corruption missed whole, the counts equal to what was injected; reconstruct and export of
the hour in memory within 20 % of the minute's, at a speed per frame within 25 %.

Usage: scripts/soak [FRAMES]  (default 360000; the binary: target/release/primas)
"""

import json
import os
import re
import socket
import struct
import subprocess
import sys
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PRIMAS = os.environ.get("PRIMAS", os.path.join(ROOT, "target/release/primas"))
FRAMES = int(sys.argv[1]) if len(sys.argv) > 1 else 360_000
SCENE = 3_600  # one minute of walking, played over and over
WORK = os.environ.get("SOAK_DIR", "/tmp/primas-soak")
WATCHDOG_S = float(os.environ.get("SOAK_WATCHDOG_S", 3 * 3600))
failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


def proc_number(pid, name, field):
    """A number from /proc/PID/NAME (None once the process has gone)."""
    try:
        with open(f"/proc/{pid}/{name}") as f:
            return int(re.search(field + r":\s+(\d+)", f.read()).group(1))
    except (OSError, AttributeError):
        return None


def rss_kb(pid):
    return proc_number(pid, "status", "VmRSS")


def bytes_read(pid):
    """The bytes the process has read so far (the link's, nearly all of them)."""
    return proc_number(pid, "io", "rchar")


def timed(cmd, watchdog):
    """Runs cmd under /usr/bin/time -v; returns (stdout, max RSS kB, seconds)."""
    start = time.monotonic()
    p = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True, timeout=watchdog)
    seconds = time.monotonic() - start
    if p.returncode != 0:
        print(p.stdout, p.stderr)
        check(False, f"{' '.join(cmd[:2])} exited with {p.returncode}")
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr).group(1))
    return p.stdout, rss, seconds


# --- QTM RT clients (little-endian framing: size, type, body) ---------------------------

def qtm_packet(kind, body):
    return struct.pack("<II", 8 + len(body), kind) + body


class Clients:
    """Clients that join, stream 3D for a while, stall (stop reading), and leave."""

    def __init__(self, port):
        self.port, self.stop, self.stats = port, threading.Event(), {"joined": 0, "stalled": 0, "refused": 0,
                                                                     "frames": 0, "errors": 0}
        self.lock = threading.Lock()

    def count(self, key, n=1):
        with self.lock:
            self.stats[key] += n

    def one(self, stall):
        try:
            s = socket.create_connection(("127.0.0.1", self.port), timeout=5)
        except OSError:
            self.count("errors")
            return
        self.count("joined")
        try:
            s.recv(4096)  # the welcome
            s.sendall(qtm_packet(1, b"Version 1.25\0"))
            s.recv(4096)
            s.sendall(qtm_packet(1, b"StreamFrames AllFrames 3D\0"))
            until = time.monotonic() + 6.0
            while time.monotonic() < until and not self.stop.is_set():
                data = s.recv(1 << 16)
                if not data:
                    break
                self.count("frames", data.count(b"\x03\x00\x00\x00"))
            if stall:
                # Stops reading, connected, while the server goes on: its queue must stay
                # bounded and the recording unharmed.
                self.count("stalled")
                self.stop.wait(10.0)
        except OSError:
            self.count("errors")
        finally:
            s.close()

    def run(self):
        k = 0
        while not self.stop.is_set():
            threading.Thread(target=self.one, args=(k % 3 == 2,), daemon=True).start()
            k += 1
            self.stop.wait(2.0)


def main():
    os.makedirs(WORK, exist_ok=True)
    link = os.path.join(WORK, "box")
    repeats = -(-FRAMES // SCENE)
    vanish_every = max(FRAMES // 5, 1000)
    box = subprocess.Popen(
        [PRIMAS, "simulate", "--scene", "walk", "--frames", str(SCENE), "--repeat", str(repeats), "--pty", "--fast",
         "--link", link, "--corrupt-every", "1000", "--burst", "4", "--vanish-every", str(vanish_every),
         "--vanish-ms", "1000", "--link-report", os.path.join(WORK, "link.json"), "--truth",
         os.path.join(WORK, "truth")],
        stdout=subprocess.PIPE, text=True)
    print(box.stdout.readline().strip(), flush=True)
    log = os.path.join(WORK, "soak.mcap")
    start = time.monotonic()
    recorder = subprocess.Popen(
        [PRIMAS, "record", "--port", link, "--reconnect", "--reconnect-timeout", "30", "--frames", str(FRAMES),
         "--out", log, "--cameras", os.path.join(WORK, "truth/true-cameras.json"), "--live", "--qtm",
         "127.0.0.1:0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = recorder.stdout.readline()
    port = int(line.split()[-1].rsplit(":", 1)[1])
    clients = Clients(port)
    if os.environ.get("SOAK_CLIENTS", "1") != "0":
        threading.Thread(target=clients.run, daemon=True).start()
    samples = []  # (seconds, bytes read, RSS kB)
    while recorder.poll() is None:
        if time.monotonic() - start > WATCHDOG_S:
            recorder.kill()
            box.kill()
            check(False, f"the recording ended within the watchdog's {WATCHDOG_S:.0f} s")
            break
        kb, read = rss_kb(recorder.pid), bytes_read(recorder.pid)
        if kb and read is not None:
            samples.append((time.monotonic() - start, read, kb))
        time.sleep(0.5)
    clients.stop.set()
    out, err = recorder.communicate()
    seconds = time.monotonic() - start
    try:
        box.wait(timeout=30)
    except subprocess.TimeoutExpired:
        box.kill()
        check(False, "the box ended after the host stopped it")
    print(out.strip(), err.strip()[-2000:], sep="\n", flush=True)
    check(recorder.returncode == 0, f"record exited 0 (got {recorder.returncode}; 101 is a panic)")
    sent = json.load(open(os.path.join(WORK, "link.json")))
    info = json.loads(subprocess.run([PRIMAS, "info", log, "--json"], capture_output=True, text=True).stdout)
    print("box:", sent, "\nclients:", clients.stats, flush=True)
    # A point of the run is a share of the link's bytes read (of frames). The end of the run:
    # its last seconds of recording, before the file's summary is written (closing the file
    # takes memory once, reported as the peak).
    total = samples[-1][1] if samples else 1

    def rss_at(share):
        return max([kb for _, read, kb in samples if read >= share * total][:4] or [0])

    end = [kb for t, _, kb in samples if t <= 0.97 * seconds][-4:]
    rss10, rss100 = rss_at(0.1), max(end)
    growth = (rss100 - rss10) / rss10
    print(f"record: {FRAMES} frames in {seconds:.0f} s = {FRAMES / seconds:.0f} frames/s; RSS {rss10 / 1024:.1f} MiB at "
          f"10 % and {rss100 / 1024:.1f} MiB at the end ({growth * 100:+.1f} %), peak {max(k for *_, k in samples) / 1024:.1f} MiB",
          flush=True)
    curve = [rss_at(q) / 1024 for q in (0.01, 0.1, 0.25, 0.5, 0.75)]
    print("RSS at 1/10/25/50/75 % of the frames and the end: " + ", ".join(f"{m:.1f}" for m in curve + [rss100 / 1024])
          + " MiB")
    by_time = max([kb for t, _, kb in samples if t >= 0.1 * seconds][:4])
    print(f"(at 10 % of the wall time, {by_time / 1024:.1f} MiB: {(rss100 - by_time) / by_time * 100:+.1f} % to the end)")
    check(abs(growth) <= 0.05, "resident memory flat after warm-up (within 5 %)")
    check(info["frames"] == FRAMES, f"every counter stored: {info['frames']} frames of {FRAMES}")
    check(info["frames"] == sent["frames_sent"] + sent["frames_unheard"],
          f"frames = sent {sent['frames_sent']} + unheard while the port was away {sent['frames_unheard']}")
    check(info["rejected_byte_runs"] == sent["packets_corrupted"],
          f"rejected byte runs {info['rejected_byte_runs']} = packets corrupted {sent['packets_corrupted']}")
    check(info["dropped_packets"] == sent["packets_corrupted"] + 6 * sent["frames_unheard"],
          f"packets missing {info['dropped_packets']} = corrupted + 6 x unheard")
    check(info["complete_frames"] == sent["frames_sent"] - sent["frames_hit"],
          f"whole frames {info['complete_frames']} = sent - hit by corruption {sent['frames_hit']}")
    check(sent["vanished"] >= 4, f"the port vanished {sent['vanished']} times and came back")
    check(clients.stats["joined"] > 10 and clients.stats["stalled"] > 3 and clients.stats["frames"] > 0,
          f"live clients joined, streamed, stalled and left: {clients.stats}")

    # reconstruct and export: the hour against one minute of the same stream.
    cams = os.path.join(WORK, "truth/true-cameras.json")
    short_bin, short = os.path.join(WORK, "minute.bin"), os.path.join(WORK, "minute.mcap")
    subprocess.run([PRIMAS, "simulate", "--scene", "walk", "--frames", str(SCENE), "--out", short_bin, "--truth",
                    os.path.join(WORK, "minute.truth")], check=True, capture_output=True)
    subprocess.run([PRIMAS, "record", "--input", short_bin, "--out", short], check=True, capture_output=True)
    figures = {}
    for name, path, frames in [("minute", short, SCENE), ("hour", log, FRAMES)]:
        tracks = path.replace(".mcap", "-tracks.mcap")
        text, rss, s = timed([PRIMAS, "reconstruct", path, "--cameras", cams, "--out", tracks], WATCHDOG_S)
        _, rss_export, s_export = timed([PRIMAS, "export", tracks, "--format", "csv", "--out",
                                         tracks.replace(".mcap", ".csv")], WATCHDOG_S)
        figures[name] = (rss, frames / s, rss_export, frames / s_export)
        print(f"{name}: reconstruct {frames / s:.0f} frames/s, max RSS {rss / 1024:.1f} MiB; export CSV "
              f"{frames / s_export:.0f} frames/s, max RSS {rss_export / 1024:.1f} MiB", flush=True)
    (m_rss, m_fps, m_erss, m_efps), (h_rss, h_fps, h_erss, h_efps) = figures["minute"], figures["hour"]
    check(h_rss <= 1.2 * m_rss, f"reconstruct of the hour in the minute's memory ({h_rss / m_rss:.2f}x)")
    check(h_erss <= 1.2 * m_erss, f"export of the hour in the minute's memory ({h_erss / m_erss:.2f}x)")
    check(h_fps >= 0.75 * m_fps, f"reconstruct per frame as fast as the minute's ({h_fps / m_fps:.2f}x)")
    check(h_efps >= 0.75 * m_efps, f"export per frame as fast as the minute's ({h_efps / m_efps:.2f}x)")
    print("soak:", "FAILED: " + "; ".join(failures) if failures else "passed", flush=True)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
