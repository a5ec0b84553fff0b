"""The demo as a local server for the benchmarks that load it (``bench_demo_load``,
``soak_demo``): a free loopback port, the server's command, waiting for its page, stopping it."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
import urllib.request


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def demo_command(port: int, *extra: str) -> list[str]:
    """``justlmd demo`` on loopback ``port`` with ``extra`` options, in this interpreter."""
    return [sys.executable, "-m", "justlmd.cli", "demo", "--host", "127.0.0.1", "--port", str(port), *extra]


def wait_until_up(url: str, server: subprocess.Popen, timeout: float) -> float:
    """Seconds until ``url`` answers 200; an error if the server exits first or ``timeout`` passes."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if server.poll() is not None:
            raise RuntimeError(f"the demo server exited with code {server.returncode} before it came up")
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return time.perf_counter() - t0
        except OSError:
            time.sleep(0.5)
    raise TimeoutError(f"the demo server did not answer at {url} within {timeout:.0f} s")


def stop_server(server: subprocess.Popen, timeout: float = 30.0) -> None:
    """Terminate the server; kill it if it has not exited after ``timeout`` seconds."""
    server.terminate()
    try:
        server.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait()
