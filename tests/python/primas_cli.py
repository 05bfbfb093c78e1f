"""The `primas` program for the Python tests: which binary, and running it."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def primas_binary():
    """`$PRIMAS_BIN`, else the test build, else the release build; skips the test without one."""
    for candidate in [os.environ.get("PRIMAS_BIN"), ROOT / "target/debug/primas", ROOT / "target/release/primas"]:
        if candidate and pathlib.Path(candidate).is_file():
            return str(candidate)
    pytest.skip("the primas binary is not built (cargo build -p primas-host)")


def run_primas(*args):
    """Runs `primas ARGS…` (failing the test if it fails); its standard output."""
    return subprocess.run([primas_binary(), *map(str, args)], check=True, capture_output=True, text=True).stdout
