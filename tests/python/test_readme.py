"""The README's commands run as written: every fenced block marked ```` ```sh runnable ````
is run by bash in an empty folder with the built `primas` first on the PATH, and must end
with status 0, writing the files it names; every ```` ```python runnable ```` block by Python."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from primas_cli import primas_binary

ROOT = Path(__file__).resolve().parents[2]


def runnable_blocks(language="sh"):
    text = (ROOT / "README.md").read_text()
    return re.findall(rf"^```{language} runnable\n(.*?)^```", text, flags=re.S | re.M)


def test_the_readme_has_runnable_blocks():
    assert runnable_blocks("sh") and runnable_blocks("python"), "README.md lost its runnable blocks"


@pytest.mark.parametrize("index", range(len(runnable_blocks())))
def test_readme_block_runs_as_written(index, tmp_path):
    block = runnable_blocks()[index]
    env = dict(os.environ, PATH=str(Path(primas_binary()).parent) + os.pathsep + os.environ["PATH"])
    r = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, f"block {index}:\n{block}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
    # Every file the block names with --out exists and is not empty.
    for out in re.findall(r"--out (\S+)", block):
        path = tmp_path / out
        assert path.exists() and (path.is_dir() or path.stat().st_size > 0), out


@pytest.mark.parametrize("index", range(len(runnable_blocks("python"))))
def test_readme_python_block_runs_as_written(index, tmp_path):
    block = runnable_blocks("python")[index]
    r = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"python block {index}:\n{block}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
