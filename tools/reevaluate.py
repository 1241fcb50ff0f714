"""Re-run the final test of every run of a finished ``rirl compare`` folder with the current evaluation code.

``rirl compare`` re-tests a trained run when its test settings change, not when the evaluation code does;
this redoes the tests in a copy of the folder (the models as saved, no training) and redraws its tables::

    python tools/reevaluate.py runs/pd_main runs/reeval/pd_main [--reshelve]

``--reshelve``: the models were saved before the package re-layout (see ``tools/reshelve_prelayout.py``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old")
    parser.add_argument("new")
    parser.add_argument("--reshelve", action="store_true", help="models saved before commit 4dd222e")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    from sb3_rirl.experiments import compare, zoo

    zoo.register()
    old, new = Path(args.old), Path(args.new)
    if new.exists():
        raise SystemExit(f"{new} exists")
    shutil.copytree(old, new)
    if args.reshelve:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from reshelve_prelayout import reshelve

        reshelve(new)
    specs = []
    for run in json.loads((new / "compare.json").read_text())["runs"]:
        fields = {k: v for k, v in run.items() if k in compare.RunSpec.__dataclass_fields__}
        fields["eval_modes"] = tuple(fields["eval_modes"])
        spec = compare.RunSpec(**fields)
        info = compare.evaluate_run(spec, new)
        print(spec.name, {m: round(s["mean_return"], 1) for m, s in info["summary"].items()}, flush=True)
        specs.append(spec)
    compare.collect(new, specs)
    for name, path in compare.plot(new).items():
        print(f"{name}: {path}")


if __name__ == "__main__":
    main()
