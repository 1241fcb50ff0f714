"""``python -m sb3_rirl.enjoy``: rl-zoo3's own ``enjoy`` with our algorithms and environments registered.

All rl-zoo3 flags work (``-f logs/``, ``--exp-id``, ``--load-best``, ``--no-render``, ``-n``, ...)::

    python -m sb3_rirl.enjoy --algo rirl --env RFIDStoreSmall-v0 -f logs/ --no-render -n 2000
"""

from __future__ import annotations

from collections.abc import Sequence

from sb3_rirl.experiments.zoo import run_zoo


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point of ``python -m sb3_rirl.enjoy``."""
    run_zoo("enjoy", argv)


if __name__ == "__main__":
    main()
