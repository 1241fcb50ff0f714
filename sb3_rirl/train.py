"""``python -m sb3_rirl.train``: rl-zoo3's own ``train`` with our algorithms and environments registered.

Every rl-zoo3 flag works as usual (``-n``, ``--seed``, ``--eval-freq``, ``-P``, ``-tb``, ``-params``,
``-optimize``, ...). When no ``-conf`` is given and we ship a file for ``--algo``, it defaults to
``sb3_rirl/hyperparams/<algo>.yml``::

    python -m sb3_rirl.train --algo rirl --env RFIDStoreSmall-v0 -n 200000 --seed 1
"""

from __future__ import annotations

from collections.abc import Sequence

from sb3_rirl.experiments.zoo import run_zoo


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point of ``python -m sb3_rirl.train``."""
    run_zoo("train", argv)


if __name__ == "__main__":
    main()
