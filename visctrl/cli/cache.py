"""``visctrl cache``: where the compiled loops are kept, or clear them."""

from __future__ import annotations

import argparse
import sys

from .exits import EXIT_OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``visctrl cache``'s parser to ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of the ``visctrl`` parser.
    """
    cache = sub.add_parser(
        "cache",
        help="show or clear the cache of compiled loops",
        description=(
            "Compiled loops are kept in a private per-user folder ($VISCTRL_CACHE_DIR, else "
            "$XDG_CACHE_HOME/visctrl/jit, else ~/.cache/visctrl/jit), so that a new process "
            "reuses them."
        ),
    )
    cache.add_argument("action", choices=("path", "clear"), help="print the folder, or empty it")


def _cache(args, start: float) -> int:
    from ..backends.jit import cache_dir, cache_path, clear_cache

    if args.action == "clear":
        print(f"removed {clear_cache()} file(s) from the cache")
        return EXIT_OK
    path = cache_path()
    if path.exists():
        cache_dir(create=False)  # a folder that would be refused is said so
    else:  # asking where it is does not make it; the first compiled run does
        print("visctrl: the cache folder is not made yet", file=sys.stderr)
    print(path)
    return EXIT_OK
