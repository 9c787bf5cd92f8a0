"""The ``meshret`` command line: ``meshret <command> ...`` (``meshret --help`` lists the commands)."""

from __future__ import annotations

import argparse
import importlib
import sys

from ..errors import MeshretError

#: command -> (module under meshret.cli, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "inspect": ("inspect", "describe a character or motion file and how its joints map"),
    "data": ("data", "build (make) or look at (show) the embedded procedural dataset"),
    "fit": ("fit", "train a retargeter: meshret fit recipe=NAME key=value ..."),
    "recipes": ("recipes", "list the recipes with one-line descriptions"),
    "retarget": ("retarget", "retarget a clip from one character onto another (BVH and/or GLB out)"),
    "render": ("render", "render a source clip beside its retargeting: a GIF/MP4 video and/or a PNG contact sheet"),
    "evaluate": ("evaluate", "evaluate checkpoints on the four splits (Source, Copy, models): the paper's Table 1"),
    "components": ("components", "list the registered components (layouts, fields, losses, ...) and their plugins"),
    "sweep": ("sweep", "run a W&B-format sweep file locally, one process per point: meshret sweep FILE.yaml"),
    "view": ("view", "look at a retargeting in the browser: source, result and Copy side by side (the view extra)"),
    "plot": ("plot", "plot a training run's losses and validation metrics from its CSV log: meshret plot RUN_DIR"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="meshret", description="Geometry-aware skinned motion retargeting (MeshRet).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        importlib.import_module(f"meshret.cli.{module}").add_arguments(p)
    return parser


def plain_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning`` for the command line: one plain line, without the file and code line."""
    text = " ".join(str(message).split())
    print(f"meshret: warning: {text}", file=file or sys.stderr)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def main(argv=None) -> int:
    """Run one command; bad input ends in one ``meshret CMD: error: ...`` line and exit code 2."""
    import warnings

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 0
    saved = warnings.showwarning
    warnings.showwarning = plain_warning
    try:
        module = importlib.import_module(f"meshret.cli.{COMMANDS[args.command][0]}")
        return int(module.run(args) or 0)
    except MeshretError as exc:
        print(f"meshret {args.command}: error: {_first_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: one line, not a traceback; what the command had written is kept
        print(f"meshret {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a folder the user may not write, a disk full, a file that went away
        where = exc.filename or ""
        what = exc.strerror or _first_line(exc)
        print(f"meshret {args.command}: error: {where + ': ' if where else ''}{what}", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = saved
