# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct models install --from DIR|URL`` and ``cnn-fct models list``: the named models' store."""

from __future__ import annotations

import argparse

from ...core import model_store

HELP = "install the known networks (pinned SHA-256) into the model store, or list it"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's sub-commands: ``install`` and ``list``."""
    sub = parser.add_subparsers(dest="models_command", required=True)
    install = sub.add_parser("install", help="copy the known networks from a folder or an http(s) address")
    install.add_argument("--from", dest="source", required=True, metavar="DIR|URL",
                         help="a folder holding the model files (e.g. ../shared/models) or an http(s) base address")
    install.add_argument("names", nargs="*", metavar="NAME",
                         help=f"models to install (default: all of {', '.join(model_store.KNOWN_MODELS)})")
    sub.add_parser("list", help="the known models, whether each is installed, and where")


def run(args: argparse.Namespace) -> int:
    """Install or list; print where the store is."""
    if args.models_command == "install":
        # Files already in the store with the pinned checksum are kept without reading the source: say so, or an
        # empty folder or a dead address would seem to have installed them.
        kept = {row["name"] for row in model_store.listing() if row["installed"]}
        names = args.names or list(model_store.KNOWN_MODELS)
        for name, path in zip(names, model_store.install(args.source, args.names)):
            print(f"already installed {path} (SHA-256 as pinned; {args.source} not read)" if name in kept
                  else f"installed {path} from {args.source}")
        return 0
    rows = model_store.listing()  # refused before a line is printed when the store is not a folder
    print(f"model store: {model_store.store_dir()} (set {model_store.STORE_ENV} to move it)")
    for row in rows:
        where = row["path"] if row["installed"] else "not installed"
        print(f"{row['name']:<20} {where}  -- {row['description']}")
    return 0
