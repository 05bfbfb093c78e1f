"""Reconstruct, name and plot marker trajectories with matplotlib.

    python examples/plot_trajectories.py [OUT.png]

The sim's walking person (30 named markers, 6 cameras) is reconstructed from unlabeled
centres, named with a marker set learnt from its first second, and a few markers are
plotted: the top view of the path and the height over time. With a recording, the same
trajectories come from `primas export TRACKS.mcap --format csv` (or C3D/TRC).
"""

import sys

import matplotlib

matplotlib.use("Agg")  # no display needed
import matplotlib.pyplot as plt
import numpy as np

import primas


def main() -> None:
    out = sys.argv[1] if len(sys.argv) > 1 else "trajectories.png"
    walk = primas.sim_walk(cameras=6, frames=400)
    rec = primas.reconstruct(walk["cameras"], walk["frames"])
    subject = primas.MarkerSet.learn(walk["names"], walk["truth"][:100])
    named, _track = primas.label(subject, rec.points)  # (F, 30, 3), NaN where unseen
    found = np.isfinite(named[..., 0]).mean()
    print(f"{rec.points.shape[1]} tracks in {len(named)} frames; {100 * found:.1f} % of marker-frames named")
    time = np.arange(len(named)) / 100.0
    figure, (top, height) = plt.subplots(1, 2, figsize=(11, 4.5))
    for name in ["LASI", "RASI", "LHEE", "RHEE", "C7"]:
        if name not in walk["names"]:
            continue
        m = walk["names"].index(name)
        top.plot(named[:, m, 0], named[:, m, 1], label=name)
        height.plot(time, named[:, m, 2], label=name)
    top.set(xlabel="x (m)", ylabel="y (m)", title="top view", aspect="equal")
    height.set(xlabel="time (s)", ylabel="z (m)", title="height")
    height.legend()
    figure.tight_layout()
    figure.savefig(out, dpi=100)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
