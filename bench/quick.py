"""The ``--quick`` flag of the bench/ scripts: tiny sizes, so that tests/test_bench_scripts.py runs every script end
to end in seconds and a command in the README cannot rot unnoticed. The figures of a quick run mean nothing."""

from __future__ import annotations

import argparse
from typing import Optional, Sequence


def parse_args(ap: argparse.ArgumentParser, argv: Optional[Sequence[str]], **sizes) -> argparse.Namespace:
    """``ap.parse_args(argv)`` with a ``--quick`` flag that makes ``sizes`` (option dest -> value) the defaults;
    an option given explicitly still wins over its quick size."""
    shown = ", ".join(f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, (list, tuple)) else v}"
                      for k, v in sizes.items())
    ap.add_argument("--quick", action="store_true",
                    help=f"tiny sizes for a smoke test ({shown}); the figures mean nothing")
    if ap.parse_known_args(argv)[0].quick:
        ap.set_defaults(**sizes)
    return ap.parse_args(argv)
