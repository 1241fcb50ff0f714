"""``python -m sb3_rirl.train``: rl-zoo3's own ``train`` with our algorithms and environments registered.

Every rl-zoo3 flag works as usual (``-n``, ``--seed``, ``--eval-freq``, ``-P``, ``-tb``, ``-params``,
``-optimize``, ...). When no ``-conf`` is given and we ship a file for ``--algo``, it defaults to
``sb3_rirl/hyperparams/<algo>.yml``::

    python -m sb3_rirl.train --algo rirl --env RFIDStoreSmall-v0 -n 200000 --seed 1
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

from sb3_rirl import zoo

CONF_FLAGS = ("-conf", "--conf-file")


def with_default_conf(argv: Sequence[str], default_algo: str = "ppo") -> list[str]:
    """``argv`` plus ``-conf <our yml>`` for its ``--algo`` when it has no ``-conf`` and we ship one."""
    argv = list(argv)
    if any(a in CONF_FLAGS or a.startswith("--conf-file=") for a in argv):
        return argv
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default=default_algo)
    known, _ = parser.parse_known_args(argv)
    try:
        path = zoo.hyperparams_path(known.algo)
    except ValueError:
        return argv  # an rl-zoo3 algorithm we ship nothing for: rl-zoo3's own default file
    return [*argv, "-conf", str(path)]


def check_budget(argv: Sequence[str]) -> None:
    """Refuse ``-n``/``--n-timesteps`` <= 0, which rl-zoo3 silently replaces with the YAML's budget."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("-n", "--n-timesteps", type=int, default=None)
    known, _ = parser.parse_known_args(list(argv))
    if known.n_timesteps is not None and known.n_timesteps <= 0:
        print(
            f"rirl train: error: -n/--n-timesteps must be positive, got {known.n_timesteps} "
            "(omit it to train the YAML's n_timesteps)",
            file=sys.stderr,
        )
        raise SystemExit(2)


def _log_folder(argv: Sequence[str]) -> Path:
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("-f", "--log-folder", default="logs")
    return Path(parser.parse_known_args(list(argv))[0].log_folder)


def _folders(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_dir()} | ({root} if root.is_dir() else set())


def _holds_nothing(folder: Path) -> bool:
    """No model, and no CSV with a data row (Monitor files of a run that never finished an episode)."""
    for path in folder.rglob("*"):
        if path.suffix == ".zip" or (path.suffix == ".csv" and len(path.read_text().splitlines()) > 2):
            return False
    return True


def run_zoo(entry: str, argv: Sequence[str] | None = None, prog: str | None = None) -> None:
    """Run ``rl_zoo3.<entry>.<entry>()`` on ``argv`` (default ``sys.argv[1:]``) after :func:`zoo.register`.

    For ``train``, ``-conf`` defaults to our packaged file (:func:`with_default_conf`).
    """
    import importlib

    zoo.register()
    argv = list(sys.argv[1:] if argv is None else argv)
    module = importlib.import_module(f"rl_zoo3.{entry}")
    saved = sys.argv
    if entry == "train":
        check_budget(argv)
        argv = with_default_conf(argv)
    sys.argv = [prog or f"python -m sb3_rirl.{entry}", *argv]
    before = _folders(_log_folder(argv)) if entry == "train" else set()
    try:
        getattr(module, entry)()
    except BaseException:
        if entry == "train":  # a failed attempt leaves no run folders without content behind
            for folder in sorted(_folders(_log_folder(argv)) - before, key=lambda p: -len(p.parts)):
                if folder.is_dir() and _holds_nothing(folder):
                    shutil.rmtree(folder)
        raise
    finally:
        sys.argv = saved


def main(argv: Sequence[str] | None = None) -> None:
    """Entry point of ``python -m sb3_rirl.train`` and ``rirl train``."""
    run_zoo("train", argv)


if __name__ == "__main__":
    main()
