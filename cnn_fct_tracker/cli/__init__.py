# SPDX-License-Identifier: Apache-2.0
"""The ``cnn-fct`` command line: synth, track, eval, overlay, mot2bag, graph, params, train-detector and demo.

Every verb but graph and demo works without ROS; ``demo`` chains the others on a generated scene and the live
node graph. The lab's verbs (bench, tune, soak, robustness, net-faults, graph across hosts) are ``cnn-fct-lab``'s.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Mapping, Sequence
from types import ModuleType

from ..core.data.mot import MotFormatError
from ..core.model_files import ModelLoadError
from ..progress import PROGRESS_ENV
from .options import progress_switch
from .verbs import VERBS


def build_parser(prog: str, description: str, verbs: Mapping[str, ModuleType]) -> argparse.ArgumentParser:
    """Return the parser of ``prog``: ``--verbose``, ``--no-progress`` and one sub-command per verb module.

    A verb module has ``HELP`` (its line in ``--help``), ``add_arguments(parser)`` and ``run(args) -> int``.
    """
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    parser.add_argument("--no-progress", action="store_true",
                        help=f"no progress bars (they are drawn only on a terminal; {PROGRESS_ENV}=0 does the same)")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, verb in verbs.items():
        verb_parser = sub.add_parser(name, help=verb.HELP)
        verb.add_arguments(verb_parser)
        verb_parser.set_defaults(verb=verb)
    return parser


def run_verbs(prog: str, description: str, verbs: Mapping[str, ModuleType], argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run its verb; a refused input is one line on stderr and exit code 2.

    Exit codes: the verb's; 2 for bad input (``ValueError``, a bad sequence, model or bag, a file that cannot be
    read or written); 130 on Ctrl-C; 141, quietly, when the reader of standard output went away (``| head``), as
    for a tool the shell's SIGPIPE ends. Anything else is a bug and keeps its traceback.
    """
    args = build_parser(prog, description, verbs).parse_args(argv)
    # FFmpeg's own line on a video it cannot open ("moov atom not found") would come before the one error that
    # names the file; set the variable to see them (OpenCV then prints them on standard output).
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    from ..bags import BagError

    try:
        with progress_switch(args.no_progress):
            code = args.verb.run(args)
        sys.stdout.flush()  # here, not in the interpreter's exit, where a closed pipe is an ignored exception
        return code
    except BrokenPipeError as error:
        if not _stdout_closed():  # another pipe than standard output's: a file that cannot be written, said
            print(f"{prog} {args.command}: error: {error}", file=sys.stderr)
            return 2
        return 141
    except (MotFormatError, ModelLoadError, ValueError, BagError, OSError) as error:
        # OSError: a file that cannot be read or written (permissions, read-only filesystem, disk full).
        print(f"{prog} {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog} {args.command}: interrupted", file=sys.stderr)
        return 130


def _stdout_closed() -> bool:
    """Whether standard output's reader has gone; if so, point it at the null device so that exit stays quiet."""
    import select

    try:
        descriptor = sys.stdout.fileno()
        poller = select.poll()
        poller.register(descriptor, 0)  # a pipe's write end whose reader closed reports POLLERR
        if not any(events & select.POLLERR for _, events in poller.poll(0)):
            return False
        os.dup2(os.open(os.devnull, os.O_WRONLY), descriptor)
        return True
    except (OSError, ValueError):  # not a real file (a test's capture): not what broke
        return False


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``cnn-fct`` (the console script)."""
    return run_verbs("cnn-fct", __doc__, VERBS, argv)
