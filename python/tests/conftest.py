"""Fixtures shared by the package's tests: a real worker and a real coordinator, the binaries
the other tests use (GRASP_BIN, GRASP_WORKER_BIN), on free loopback ports."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
GRASP_BIN = Path(os.environ.get("GRASP_BIN", ROOT / "target" / "release" / "grasp"))
WORKER_BIN = Path(
    os.environ.get("GRASP_WORKER_BIN", ROOT / "target" / "release" / "grasp-worker")
)


@pytest.fixture
def worker(tmp_path):
    """A real grasp-worker process on a free loopback port, with a bearer token; yields its
    address and the token file, and stops it afterwards."""
    token_file = tmp_path / "token"
    token_file.write_text("python-test-token\n")
    process = subprocess.Popen(
        [str(WORKER_BIN), "--listen", "127.0.0.1:0", "--token-file", str(token_file)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        line = process.stdout.readline()
        assert line.startswith("listening on "), line
        yield line.split()[-1], token_file
    finally:
        process.kill()
        process.wait(timeout=10)


@pytest.fixture
def coordinator(worker):
    """A real `grasp coordinator` in front of the worker fixture's process, with its token;
    yields its URL and the token file."""
    address, token_file = worker
    process = subprocess.Popen(
        [
            str(GRASP_BIN), "coordinator", "--listen", "127.0.0.1:0", "--workers", address,
            "--store", ":memory:",
            "--token-file", str(token_file),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        line = process.stdout.readline()
        assert line.startswith("listening on "), line
        yield "http://" + line.split()[-1], token_file
    finally:
        process.kill()
        process.wait(timeout=10)
