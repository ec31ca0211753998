"""Fixtures shared by the package's tests: a real worker and a real coordinator, the binaries
the other tests use (GRASP_BIN, GRASP_WORKER_BIN), on free loopback ports."""

import contextlib
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
GRASP_BIN = Path(os.environ.get("GRASP_BIN", ROOT / "target" / "release" / "grasp"))
WORKER_BIN = Path(
    os.environ.get("GRASP_WORKER_BIN", ROOT / "target" / "release" / "grasp-worker")
)


@contextlib.contextmanager
def announced(*command: str):
    """A server process that prints "listening on ADDR" first: yields ADDR, kills it after."""
    process = subprocess.Popen(
        list(command), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        line = process.stdout.readline()
        assert line.startswith("listening on "), line
        yield line.split()[-1]
    finally:
        process.kill()
        process.wait(timeout=10)


def coordinator_command(address: str, token_file: Path, store: str = ":memory:") -> list:
    """`grasp coordinator` on a free loopback port over the worker at `address`."""
    return [
        str(GRASP_BIN), "coordinator", "--listen", "127.0.0.1:0", "--workers", address,
        "--store", store, "--token-file", str(token_file),
    ]


@pytest.fixture
def worker(tmp_path):
    """A real grasp-worker process on a free loopback port, with a bearer token; yields its
    address and the token file, and stops it afterwards."""
    token_file = tmp_path / "token"
    token_file.write_text("python-test-token\n")
    command = [str(WORKER_BIN), "--listen", "127.0.0.1:0", "--token-file", str(token_file)]
    with announced(*command) as address:
        yield address, token_file


@pytest.fixture
def coordinator(worker):
    """A real `grasp coordinator` in front of the worker fixture's process, with its token;
    yields its URL and the token file."""
    address, token_file = worker
    with announced(*coordinator_command(address, token_file)) as listening:
        yield "http://" + listening, token_file
