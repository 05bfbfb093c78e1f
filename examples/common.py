"""What the examples share: finding the `primas` program and making a recording with it."""

import os
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def primas_binary() -> str:
    """`PRIMAS_BIN`, a build in this checkout, or `primas` on the PATH."""
    for candidate in [os.environ.get("PRIMAS_BIN"), ROOT / "target/release/primas", ROOT / "target/debug/primas"]:
        if candidate and Path(candidate).is_file():
            return str(candidate)
    found = shutil.which("primas")
    if found:
        return found
    raise SystemExit("the primas program is not built: cargo install --path crates/host (or set PRIMAS_BIN)")


def primas(*args) -> str:
    """Runs `primas ARGS…` and returns what it printed."""
    return subprocess.run([primas_binary(), *map(str, args)], check=True, capture_output=True, text=True).stdout


def simulated_recording(scene: str, folder: Path, frames: int = 600) -> Path:
    """A recording of the virtual box (`primas simulate` → `primas record`), with the true
    cameras in `folder/truth/true-cameras.json`."""
    folder.mkdir(parents=True, exist_ok=True)
    stream, recording = folder / f"{scene}.bin", folder / f"{scene}.mcap"
    primas("simulate", "--scene", scene, "--frames", frames, "--fast", "--out", stream, "--truth", folder / "truth")
    primas("record", "--input", stream, "--out", recording)
    return recording
