"""Load test of the web demo: bursts of concurrent ``gradio_client`` requests against a small queue.

Starts the real server (``justlmd demo --port P --queue-size Q``) in its own process, then sends
``--rounds`` bursts of ``--requests`` simultaneous requests (an example song, ``--seconds`` of
dance, ``--steps`` steps, the app's default figure and video size), and a final single request.
Every request must either complete or be refused with gradio's "Queue is full" error, and the
server must still answer at the end. The server's resident memory (psutil; the Python process,
and its ffmpeg children separately) is sampled every 0.1 s: idle, after one warm-up
request (the first request imports and allocates what later ones reuse), the peak during each
burst, after each burst and at the end. Prints a table and writes
``benchmarks/results/demo_load.json``.

    python benchmarks/bench_demo_load.py                       # the bundled model
    python benchmarks/bench_demo_load.py --model DIR --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")

import psutil  # noqa: E402
from _served_demo import demo_command, free_port, stop_server, wait_until_up  # noqa: E402

from justlmd.lmd_dataset.core.io_utils import atomic_path  # noqa: E402

MB = 2**20
_COLUMNS = (("ok", "d"), ("queue_full", "d"), ("first_ok_s", ".1f"), ("last_ok_s", ".1f"),
            ("peak_rss_mb", ".0f"), ("peak_ffmpeg_rss_mb", ".0f"), ("rss_mb", ".0f"))  # fmt: skip


class MemorySampler:
    """Samples the RSS of a process (and, separately, of its children) in a background thread."""

    def __init__(self, pid: int, interval: float = 0.1):
        self.proc = psutil.Process(pid)
        self.interval = interval
        self.peak = 0
        self.peak_children = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def rss(self) -> int:
        return self.proc.memory_info().rss

    def children_rss(self) -> int:
        """RSS of the ffmpeg encoders. Only exec'ed ffmpeg processes count: between fork and exec
        a child shares the parent's pages and would report the server's whole RSS again."""
        total = 0
        for c in self.proc.children(recursive=True):
            try:
                if c.name() == "ffmpeg":
                    total += c.memory_info().rss
            except psutil.Error:  # a child that just exited
                pass
        return total

    def reset_peak(self) -> None:
        self.peak, self.peak_children = self.rss(), 0

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.peak = max(self.peak, self.rss())
                self.peak_children = max(self.peak_children, self.children_rss())
            except psutil.Error:
                return
            time.sleep(self.interval)

    def __enter__(self) -> MemorySampler:
        self.reset_peak()
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def _burst(client, args: tuple, n: int) -> list[dict]:
    """Submit ``n`` requests at once; each one's outcome and seconds from the burst's start to its end."""
    from gradio_client.utils import QueueError

    t0 = time.perf_counter()
    jobs = [client.submit(*args, api_name="/generate") for _ in range(n)]
    out: list[dict] = [{} for _ in jobs]

    def wait(i: int) -> None:
        try:
            res = jobs[i].result(timeout=900)
            outcome = "ok" if "of dance" in res[-1] else "bad output"
        except QueueError as exc:
            outcome = "queue full" if "Queue is full" in str(exc) else f"queue error: {exc}"
        except Exception as exc:  # recorded, and fails the run
            outcome = f"{type(exc).__name__}: {exc}"
        out[i] = {"outcome": outcome, "seconds": time.perf_counter() - t0}

    waiters = [threading.Thread(target=wait, args=(i,)) for i in range(n)]
    for w in waiters:
        w.start()
    for w in waiters:
        w.join()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--model", default=None, help="pipeline folder (default: $JUSTLMD_MODEL or the bundled model)"
    )
    p.add_argument("--requests", type=int, default=8, help="concurrent requests per burst (default 8)")
    p.add_argument("--queue-size", type=int, default=4, help="the server's queue size (default 4)")
    p.add_argument("--rounds", type=int, default=3, help="bursts (default 3)")
    p.add_argument("--seconds", type=float, default=5.0, help="seconds of dance per request (default 5)")
    p.add_argument("--steps", type=int, default=10, help="diffusion steps per request (default 10)")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "demo_load.json")
    args = p.parse_args(argv)

    from gradio_client import Client, handle_file

    from justlmd.demo.app import load_examples, resolve_model_path

    model = resolve_model_path(args.model)
    example = load_examples()[0]
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    env = {
        **os.environ,
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
        "GRADIO_ANALYTICS_ENABLED": "False",
    }
    cmd = demo_command(port, "--queue-size", str(args.queue_size), "--model", str(model))
    print("server:", " ".join(cmd[1:]), flush=True)
    log = tempfile.NamedTemporaryFile("w+", prefix="justlmd-demo-server-", suffix=".log", delete=False)
    server = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
    rows: list[dict] = []
    try:
        startup = wait_until_up(url, server, timeout=300)
        client = Client(url, verbose=False)
        req = (handle_file(example["audio"]), example["lrc"], None, 0.0, args.seconds, args.steps,
               2.0, 1.0, 0, "model default", "mannequin")  # fmt: skip
        with MemorySampler(server.pid) as mem:
            idle = mem.rss()
            rows.append({"phase": "idle, model loaded", "rss_mb": idle / MB})
            t = time.perf_counter()
            client.predict(*req, api_name="/generate")
            before = mem.rss()
            rows.append({"phase": "after one warm-up request", "ok": 1, "last_ok_s": time.perf_counter() - t,
                         "peak_rss_mb": mem.peak / MB, "rss_mb": before / MB})  # fmt: skip
            bursts = []
            for r in range(args.rounds):
                mem.reset_peak()
                results = _burst(client, req, args.requests)
                after = mem.rss()
                bursts.append(results)
                n_ok = sum(x["outcome"] == "ok" for x in results)
                n_full = sum(x["outcome"] == "queue full" for x in results)
                ok_times = sorted(x["seconds"] for x in results if x["outcome"] == "ok")
                rows.append({
                    "phase": f"burst {r + 1}: {args.requests} at once",
                    "ok": n_ok, "queue_full": n_full, "other": args.requests - n_ok - n_full,
                    "first_ok_s": ok_times[0] if ok_times else None,
                    "last_ok_s": ok_times[-1] if ok_times else None,
                    "peak_rss_mb": mem.peak / MB, "peak_ffmpeg_rss_mb": mem.peak_children / MB,
                    "rss_mb": after / MB,
                })  # fmt: skip
            t = time.perf_counter()
            final = client.predict(*req, api_name="/generate")
            final_s = time.perf_counter() - t
            end = mem.rss()
            rows.append({"phase": "final single request", "ok": int("of dance" in final[-1]), "last_ok_s": final_s,
                         "rss_mb": end / MB})  # fmt: skip
        alive = server.poll() is None
    except BaseException:
        log.flush()
        print("server log (tail):\n" + Path(log.name).read_text(errors="replace")[-3000:], file=sys.stderr)
        raise
    finally:
        stop_server(server)
        log.close()
        os.unlink(log.name)

    outcomes = [x["outcome"] for b in bursts for x in b]
    clean = all(o in ("ok", "queue full") for o in outcomes)
    print(
        f"\nserver up in {startup:.1f} s; model {model}; {args.seconds:g} s of dance, {args.steps} steps per request"
    )
    print(
        f"{'phase':34s} {'ok':>3s} {'full':>4s} {'first s':>8s} {'last s':>7s} {'peak MB':>8s} {'ffmpeg MB':>9s} {'RSS MB':>7s}"
    )
    for row in rows:
        cells = {k: (format(row[k], fmt) if row.get(k) is not None else "") for k, fmt in _COLUMNS}
        print(
            f"{row['phase']:34s} {cells['ok']:>3s} {cells['queue_full']:>4s} {cells['first_ok_s']:>8s} "
            f"{cells['last_ok_s']:>7s} {cells['peak_rss_mb']:>8s} {cells['peak_ffmpeg_rss_mb']:>9s} "
            f"{cells['rss_mb']:>7s}"
        )
    growth = (end - before) / MB
    print(
        f"RSS: idle {idle / MB:.0f} MB, after warm-up {before / MB:.0f} MB, at the end {end / MB:.0f} MB "
        f"({growth:+.0f} MB after warm-up); every request ok or queue-full: {clean}; server alive: {alive}"
    )

    report = {
        "benchmark": "demo load (gradio_client bursts against justlmd demo)",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "model": str(model),
        "settings": {
            "requests_per_burst": args.requests,
            "queue_size": args.queue_size,
            "rounds": args.rounds,
            "seconds_of_dance": args.seconds,
            "steps": args.steps,
            "figure": "mannequin",
            "song": Path(example["audio"]).name,
        },  # fmt: skip
        "machine": {
            "cpu_count": os.cpu_count(),
            "load_average_at_end": [round(x, 2) for x in os.getloadavg()],
            "platform": platform.platform(),
            "python": platform.python_version(),
            "OMP_NUM_THREADS": env["OMP_NUM_THREADS"],
        },
        "server_startup_seconds": round(startup, 2),
        "rows": [{k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.items()} for r in rows],
        "bursts": [[{**x, "seconds": round(x["seconds"], 2)} for x in b] for b in bursts],
        "rss_idle_mb": round(idle / MB, 1),
        "rss_after_warmup_mb": round(before / MB, 1),
        "rss_end_mb": round(end / MB, 1),
        "rss_growth_after_warmup_mb": round(growth, 1),
        "all_ok_or_queue_full": clean,
        "server_alive_at_end": alive,
        "final_request_ok": "of dance" in final[-1],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        tmp.write_text(json.dumps(report, indent=2) + "\n")
    print(f"-> {args.out}")
    return 0 if clean and alive and report["final_request_ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
