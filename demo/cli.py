"""``justlmd demo [--host 127.0.0.1] [--port 7860] [--share] [--model DIR]``: serve the web demo.

The same without the ``justlmd`` command: ``python -m justlmd.demo.cli [options]`` (:func:`main`;
a Space's ``app.py`` calls it). The model is ``--model DIR``, else ``$JUSTLMD_MODEL``, else the
bundled LMD-Synth model (``pipelines/pretrained/lmd-synth-tiny``). The server listens on
``$GRADIO_SERVER_NAME`` / ``$GRADIO_SERVER_PORT`` when set, else 127.0.0.1:7860.

This module imports :mod:`justlmd.demo.app` (and gradio) only when it runs; ``app`` never
imports it back.
"""

from __future__ import annotations

import argparse
import os
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    import importlib.util

    for name in ("gradio", "matplotlib"):
        if importlib.util.find_spec(name) is None:
            # justlmd.cli turns this into one line naming the 'demo' extra (also for --help).
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
    parser.add_argument(
        "--host",
        default=os.environ.get("GRADIO_SERVER_NAME", "127.0.0.1"),
        help="address to listen on (default: %(default)s; 0.0.0.0 for every interface)",
    )
    parser.add_argument(
        "--port",
        type=int,
        default=int(os.environ.get("GRADIO_SERVER_PORT", "7860")),
        help="port (default: %(default)s)",
    )
    parser.add_argument(
        "--share",
        action="store_true",
        help="also open a temporary public gradio.live link (uses the network)",
    )
    parser.add_argument(
        "--model",
        default=None,
        help="pipeline folder (default: $JUSTLMD_MODEL, else the bundled LMD-Synth model)",
    )
    fast = parser.add_mutually_exclusive_group()
    fast.add_argument(
        "--fast-model",
        default=None,
        help="a distilled few-step student offered as the default sampler (default: the bundled "
        "student, when the model is the bundled one)",
    )
    fast.add_argument(
        "--no-fast-model", action="store_true", help="offer only the diffusion model's samplers"
    )
    parser.add_argument("--device", default=None, help="torch device (default: cuda if available, else cpu)")
    parser.add_argument(
        "--queue-size",
        type=int,
        default=16,
        help="requests that may wait; more are refused (default: %(default)s)",
    )
    parser.add_argument(
        "--max-seconds",
        type=float,
        default=None,
        help="longest excerpt per request in seconds (default: 60 on CPU, 180 on a GPU)",
    )


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.port <= 65535:
        raise ValueError(f"--port must be within 1..65535, got {args.port}")
    if args.queue_size < 1:
        raise ValueError(f"--queue-size must be >= 1, got {args.queue_size}")
    if args.max_seconds is not None and not args.max_seconds >= 1:
        raise ValueError(f"--max-seconds must be >= 1, got {args.max_seconds}")
    if args.device:  # before the model is loaded: "cuda" on a CPU-only install is one clear line
        from justlmd.pipelines import resolve_device

        resolve_device(args.device, "--device")
    from justlmd.demo.app import launch_demo

    launch_demo(
        model=args.model,
        host=args.host,
        port=args.port,
        share=args.share,
        device=args.device,
        queue_size=args.queue_size,
        max_seconds=args.max_seconds,
        fast_model=False if args.no_fast_model else args.fast_model,
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m justlmd.demo.cli [--host --port --share --model ...]``; user errors (a bad
    folder, a bad port) are one line on stderr and exit status 2, as with ``justlmd demo``."""
    parser = argparse.ArgumentParser(prog="python -m justlmd.demo.cli", description="JustLMD Gradio demo")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (ValueError, FileNotFoundError, NotADirectoryError, PermissionError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
