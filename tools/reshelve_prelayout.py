"""Re-save models trained before the package re-layout (commit 4dd222e) so the current code loads them.

Models saved before it pickle their policy class as ``sb3_rirl.policies.*`` (now ``sb3_rirl.networks.*``).
This loads such a model with the old module names pointing at the new modules (the parameters are the same
before and after the re-layout: tests/test_same_params.py) and saves it again, in place, in a copy of the
run folder::

    python tools/reshelve_prelayout.py OLD_RUN NEW_RUN     # e.g. runs/x/runs/rirl/seed_0 -> converted/...

then ``rirl agents pack NEW_RUN --commit <training commit> --command "..." --note "..."``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from sb3_rirl.networks import discriminator, policies, recurrent

OLD_MODULES = {
    "sb3_rirl.policies": policies,
    "sb3_rirl.discriminator": discriminator,
    "sb3_rirl.recurrent": recurrent,
}


def reshelve(folder: Path) -> list[Path]:
    """Load and save again, in place, every rl-zoo3 model zip under ``folder`` (a run or a comparison)."""
    from sb3_rirl.algos import get_algo
    from sb3_rirl.experiments import zoo

    zoo.register()
    sys.modules.update(OLD_MODULES)
    done = []
    for path in sorted(folder.glob("**/zoo/*/*/*.zip")):
        get_algo(path.parent.parent.name).load(path, device="cpu").save(path)
        done.append(path)
    return done


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old_run")
    parser.add_argument("new_run")
    args = parser.parse_args()
    old, new = Path(args.old_run), Path(args.new_run)
    if new.exists():
        raise SystemExit(f"{new} exists")
    shutil.copytree(old, new)
    for path in reshelve(new):
        print(f"re-saved {path}")


if __name__ == "__main__":
    main()
