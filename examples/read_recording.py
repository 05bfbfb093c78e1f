"""Read a primas recording with the `mcap` package (`pip install mcap`): no primas needed.

    python examples/read_recording.py [REC.mcap]

Every message is JSON with a JSON schema, so any MCAP reader (Python, C++, Foxglove) reads
it. Without an argument the virtual box records a short wand trial first.
"""

import json
import sys
from collections import Counter
from pathlib import Path

from mcap.reader import make_reader

from common import simulated_recording


def main() -> None:
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else simulated_recording("wand", Path("example-output"), 200)
    with open(path, "rb") as f:
        reader = make_reader(f)
        counts = Counter()
        markers_per_camera = Counter()
        first = None
        for _schema, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
            if channel.topic == "/primas/centres":
                frame = json.loads(message.data)
                first = first or frame
                for c, camera in enumerate(frame["cameras"]):
                    if camera is not None:  # None: the camera's packet was lost
                        markers_per_camera[c] += len(camera["markers"])
    print(f"{path}: {counts['/primas/centres']} frames")
    for topic, n in sorted(counts.items()):
        print(f"  {topic}: {n} messages")
    frames = max(counts["/primas/centres"], 1)
    for c in sorted(markers_per_camera):
        print(f"  camera {c}: {markers_per_camera[c] / frames:.2f} markers a frame")
    if first:
        x, y, area, flags = first["cameras"][0]["markers"][0]
        print(f"  frame {first['frame']}, camera 0, first marker at ({x:.3f}, {y:.3f}) px, {area} px")


if __name__ == "__main__":
    main()
