"""
``DeepMDP(defaults="authors")`` against the authors' DeepMDP (``agents/deepmdp.py``: ``DeepMDPAgent``, ``cfgs/agent/deepmdp_aug.yaml``), update for update: the machinery,
the harness's changes on their side and the tolerances are ``authors_reference_dbc.py``'s.

    OMP_NUM_THREADS=1 python benchmarks/authors_reference_deepmdp.py --hpg-path /work/ref/hpg [--out FILE]
"""

from __future__ import annotations

import argparse
from typing import Any

from authors_reference_dbc import add_arguments, main, run_algo

__all__ = ["add_arguments", "run"]


def run(args: argparse.Namespace) -> dict[str, Any]:
    return run_algo("deepmdp", args)


if __name__ == "__main__":
    main("deepmdp")
