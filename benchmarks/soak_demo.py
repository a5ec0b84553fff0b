"""Soak test of the served demo: many requests through ``gradio_client`` on loopback.

Starts ``justlmd demo`` (the real command, its real start-up) on 127.0.0.1 in a child process with
its own temporary folder (``TMPDIR``, ``GRADIO_TEMP_DIR``), then sends

1. one request (the reference point for memory),
2. ``--sequential`` requests one after another,
3. ``--rounds`` rounds of ``--concurrent`` requests at once,
4. (``--timing``) ``--concurrent`` requests of ``--timing-seconds`` one after another, then the same
   number at once: the ratio of the two wall times says whether concurrent requests share the
   cores well (issue target: at most 1.3x),

and reports server errors, the server's resident memory (RSS, its whole process tree) after the
first request, the peak and at the end, and how many files its temporary folders hold. Every
request is bounded by ``--request-timeout`` and the whole run by ``--max-minutes``; the server is
stopped at the end whatever happens.

    python benchmarks/soak_demo.py                           # 100 + 20 x 4 short requests
    python benchmarks/soak_demo.py --sequential 10 --rounds 2 # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from _machine import MachineProbe  # noqa: E402
from _served_demo import demo_command, free_port, stop_server  # noqa: E402


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    p.add_argument("--model", default=None, help="pipeline folder (default: the bundled model)")
    p.add_argument("--song", type=Path, default=None, help="audio file (default: the first demo example)")
    p.add_argument("--seconds", type=float, default=2.0, help="dance length of a soak request")
    p.add_argument("--sampler", default="fast: distilled student", help="the page's sampler choice")
    p.add_argument("--sequential", type=int, default=100)
    p.add_argument("--rounds", type=int, default=20)
    p.add_argument("--concurrent", type=int, default=4)
    p.add_argument("--timing", action="store_true", help="also time concurrent vs one-after-another")
    p.add_argument("--timing-seconds", type=float, default=15.0)
    p.add_argument(
        "--keep-seconds",
        type=float,
        default=120.0,
        help="the demo's output lifetime during the soak (default 120 s; the served default is an hour)",
    )
    p.add_argument("--request-timeout", type=float, default=300.0)
    p.add_argument("--max-minutes", type=float, default=60.0)
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "soak_demo.json")
    p.add_argument("--quick", action="store_true", help="5 + 1 x 4 requests: a smoke test, not a measurement")
    args = p.parse_args(argv)
    if args.quick:
        args.sequential, args.rounds = 5, 1
    return args


def _tree_rss(pid: int) -> int:
    import psutil

    try:
        proc = psutil.Process(pid)
        total = proc.memory_info().rss
        for child in proc.children(recursive=True):
            try:
                total += child.memory_info().rss
            except psutil.Error:
                pass
        return total
    except psutil.Error:
        return 0


def _count_files(root: Path) -> int:
    return sum(len(files) for _, _, files in os.walk(root))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from gradio_client import Client, handle_file

    probe = MachineProbe()
    song = args.song
    if song is None:
        examples = json.loads((REPO / "demo" / "examples" / "examples.json").read_text())
        first = examples[0] if isinstance(examples, list) else examples["examples"][0]
        song = REPO / "demo" / "examples" / first["audio"]
    deadline = time.monotonic() + args.max_minutes * 60
    port = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="justlmd-soak-"))
    env = dict(os.environ, TMPDIR=str(tmp), GRADIO_TEMP_DIR=str(tmp / "gradio"), HF_HUB_OFFLINE="1")
    if args.keep_seconds is not None:  # the demo's output schedule, shortened so the soak sees it work
        env["JUSTLMD_DEMO_KEEP_SECONDS"] = str(args.keep_seconds)
    cmd = demo_command(port)
    if args.model:
        cmd += ["--model", args.model]
    log_path = tmp.with_suffix(".log")
    log = open(log_path, "w")  # noqa: SIM115  (closed at the end)
    t_start = time.perf_counter()
    server = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=str(REPO))
    result: dict = {
        "benchmark": "soak_demo",
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    errors: list[str] = []
    rss: list[tuple[str, int, int]] = []  # (phase, request index, bytes)
    peak = [0]
    stop = threading.Event()

    def sample_rss() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], _tree_rss(server.pid))
            time.sleep(0.2)

    try:
        while "Running on" not in log_path.read_text(errors="replace"):
            if server.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"soak_demo: the demo did not start:\n{log_path.read_text()[-3000:]}")
            time.sleep(0.5)
        result["page_up_s"] = time.perf_counter() - t_start
        threading.Thread(target=sample_rss, daemon=True).start()
        client = Client(f"http://127.0.0.1:{port}/", verbose=False)

        def request(seconds: float) -> float:
            t = time.perf_counter()
            out = client.submit(
                handle_file(str(song)), "", None, 0.0, seconds, 50, 2.0, 1.0, 0, args.sampler, "stick figure",
                api_name="/generate",
            ).result(timeout=args.request_timeout)  # fmt: skip
            if f"{seconds:.1f} s of dance" not in out[-1]:
                raise RuntimeError(f"unexpected status {out[-1]!r}")
            return time.perf_counter() - t

        def guarded(seconds: float) -> float | None:
            if time.monotonic() > deadline:
                errors.append("time limit reached")
                return None
            try:
                return request(seconds)
            except Exception as exc:  # counted and reported
                errors.append(f"{type(exc).__name__}: {str(exc)[:200]}")
                return None

        first = guarded(args.seconds)
        result["first_request_s"] = first
        rss.append(("first", 0, _tree_rss(server.pid)))
        files_first = _count_files(tmp)
        times = []
        for i in range(args.sequential):
            times.append(guarded(args.seconds))
            if (i + 1) % 10 == 0:
                rss.append(("sequential", i + 1, _tree_rss(server.pid)))
                print(f"  sequential {i + 1}/{args.sequential}: RSS {rss[-1][2] / 2**20:.0f} MB", flush=True)
        with ThreadPoolExecutor(args.concurrent) as pool:
            for r in range(args.rounds):
                times += list(pool.map(guarded, [args.seconds] * args.concurrent))
                rss.append(("concurrent", r + 1, _tree_rss(server.pid)))
                print(f"  round {r + 1}/{args.rounds}: RSS {rss[-1][2] / 2**20:.0f} MB", flush=True)
            if args.timing:
                t = time.perf_counter()
                one_by_one = [guarded(args.timing_seconds) for _ in range(args.concurrent)]
                result["timing_sequential_s"] = time.perf_counter() - t
                t = time.perf_counter()
                together = list(pool.map(guarded, [args.timing_seconds] * args.concurrent))
                result["timing_concurrent_s"] = time.perf_counter() - t
                result["timing_requests"] = {"one_by_one": one_by_one, "together": together}
                result["timing_ratio"] = result["timing_concurrent_s"] / result["timing_sequential_s"]
        time.sleep(1.0)
        rss.append(("end", len(times), _tree_rss(server.pid)))
        ok = [t for t in times if t is not None]
        result.update(
            requests=len(times) + 1,
            ok=len(ok) + (first is not None),
            errors=errors,
            median_request_s=sorted(ok)[len(ok) // 2] if ok else None,
            rss_first_mb=rss[0][2] / 2**20,
            rss_end_mb=rss[-1][2] / 2**20,
            rss_peak_mb=peak[0] / 2**20,
            rss_growth=(rss[-1][2] / rss[0][2] - 1.0) if rss[0][2] else None,
            rss_trace_mb=[(phase, i, round(b / 2**20, 1)) for phase, i, b in rss],
            temp_files_after_first=files_first,
            temp_files_end=_count_files(tmp),
        )
    finally:
        stop.set()
        stop_server(server, timeout=20)
        log.close()
    server_log = log_path.read_text(errors="replace")
    result["server_tracebacks"] = len(re.findall(r"^Traceback", server_log, flags=re.M))
    result["startup_lines"] = [ln for ln in server_log.splitlines() if ln.startswith("JustLMD demo:")]
    result["settings"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    result["machine"] = probe.info()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")

    print("\nDemo soak (gradio_client on 127.0.0.1)\n")
    print(
        "| requests | ok | server errors | tracebacks | RSS first MB | RSS end MB | peak MB | growth | temp files first / end |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    g = result.get("rss_growth")
    print(
        f"| {result.get('requests')} | {result.get('ok')} | {len(errors)} | {result['server_tracebacks']} "
        f"| {result.get('rss_first_mb', 0):.0f} | {result.get('rss_end_mb', 0):.0f} | {result.get('rss_peak_mb', 0):.0f} "
        f"| {'n/a' if g is None else f'{g * 100:+.1f} %'} | {result.get('temp_files_after_first')} / {result.get('temp_files_end')} |"
    )
    if "timing_ratio" in result:
        print(
            f"\n{args.concurrent} requests of {args.timing_seconds:g} s: one after another "
            f"{result['timing_sequential_s']:.1f} s, at once {result['timing_concurrent_s']:.1f} s "
            f"-> {result['timing_ratio']:.2f}x"
        )
    for line in result["startup_lines"]:
        print(line)
    if errors:
        print("errors:", *errors[:10], sep="\n  ")
    return 0 if not errors and result["server_tracebacks"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
