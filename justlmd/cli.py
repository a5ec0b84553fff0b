"""The ``justlmd`` command line: one sub-command per job, each defined next to its code.

Every sub-command module exposes ``add_arguments(parser)`` and ``run(args) -> int``; they are
imported lazily so ``justlmd --help`` stays fast and a sub-command only pays for its own imports.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import sys
import warnings

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "prepare": (
        "justlmd.lmd_dataset.hub.prepare",
        "build the JustLMD dataset from a raw download and export Parquet + card",
    ),
    "synth": ("justlmd.lmd_dataset.synth.cli", "generate LMD-Synth, a synthetic music + lyrics + dance set"),
    "ingest": (
        "justlmd.lmd_dataset.ingest.song",
        "add a new song from a video (or audio), an EasyMocap fit and an LRC",
    ),
    "train": (
        "justlmd.pipelines.train_cli",
        "train the denoiser with accelerate and export a pipeline folder",
    ),
    "generate": ("justlmd.pipelines.generate_cli", "generate a dance for a song and its lyrics"),
    "evaluate": (
        "justlmd.pipelines.evaluation",
        "score a model on a dataset (FID, Div, BAS, PFC, gesture accuracy)",
    ),
    "export": (
        "justlmd.pipelines.export.cli",
        "export a motion file to mp4, bvh, npz, EasyMocap json or glb",
    ),
    "demo": ("justlmd.demo.cli", "launch the Gradio web demo"),
    "space": ("justlmd.demo.space", "assemble a Hugging Face Space folder for the demo"),
}


# Optional packages by import name -> the extra that installs them.
EXTRAS: dict[str, str] = {
    "gradio": "demo", "gradio_client": "demo", "matplotlib": "demo", "mannequin": "demo",
    "selenium": "dev", "bvhio": "dev", "psutil": "dev", "pytest": "dev",
}  # fmt: skip


def missing_extra_message(command: str, exc: ModuleNotFoundError) -> str | None:
    """One line naming the extra to install for a missing optional package, or None when the
    missing module is not one of :data:`EXTRAS` (then it is a real bug or a broken install)."""
    top = (exc.name or "").split(".")[0]
    extra = EXTRAS.get(top)
    if extra is None:
        return None
    return (
        f"justlmd {command}: error: needs the '{top}' package of the '{extra}' extra: "
        f'pip install "justlmd[{extra}]"'
    )


@contextlib.contextmanager
def extras_hint(command: str):
    """Turn a ModuleNotFoundError of an optional package into :func:`missing_extra_message`'s
    one line and exit status 2 (``SystemExit``); any other missing module is raised as it is."""
    try:
        yield
    except ModuleNotFoundError as exc:
        msg = missing_extra_message(command, exc)
        if msg is None:
            raise
        print(msg, file=sys.stderr)
        raise SystemExit(2) from None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the sub-command named in ``argv`` (default ``sys.argv[1:]``) imports its module."""
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog="justlmd", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module_name)
        # Only import the module whose arguments are needed: ``justlmd synth --help`` must not
        # import torch-heavy training code.
        if argv and argv[0] == name:
            with extras_hint(name):
                importlib.import_module(module_name).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    with extras_hint(args.command):
        module = importlib.import_module(args._module)
    with warnings.catch_warnings(), extras_hint(args.command):
        # A warning is one line naming the command, not Python's two lines pointing into a library.
        warnings.showwarning = _show_warning(args.command)
        try:
            return int(module.run(args) or 0)
        except (ValueError, FileNotFoundError, FileExistsError, PermissionError, NotADirectoryError) as exc:
            # User errors (bad file, bad field): one clear line, not a traceback.
            print(f"justlmd {args.command}: error: {exc}", file=sys.stderr)
            return 2


def _show_warning(command: str):
    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())
        kind = "" if issubclass(category, UserWarning) else f" ({category.__name__})"
        print(f"justlmd {command}: warning{kind}: {text}", file=file or sys.stderr)

    return show


if __name__ == "__main__":
    sys.exit(main())
