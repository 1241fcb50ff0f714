"""The argument types and options the ``rirl`` commands share (``rirl demos`` and the others)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["POSITIVE", "SEED", "add_env_kwargs", "check_out_folder", "int_at_least"]


def int_at_least(minimum: int) -> Any:
    """An argparse ``type``: an integer >= ``minimum`` (a clear error otherwise, before anything runs)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    parse.__name__ = "positive integer" if minimum == 1 else f"integer >= {minimum}"
    return parse


POSITIVE = int_at_least(1)
SEED = int_at_least(0)  # gymnasium refuses negative seeds


def _env_kwargs_action() -> type[argparse.Action]:
    from rl_zoo3.utils import StoreDict

    class EnvKwargsAction(StoreDict):
        """``--env-kwargs``: rl-zoo3's ``k:v`` pairs (its ``StoreDict``) or one JSON object; bad values are a
        one-line argparse error."""

        def __call__(
            self, parser: Any, namespace: Any, values: Any, option_string: str | None = None
        ) -> None:
            values = [values] if isinstance(values, str) else list(values)
            if len(values) == 1 and values[0].lstrip().startswith("{"):
                try:
                    parsed = json.loads(values[0])
                except json.JSONDecodeError as exc:
                    parser.error(f"{option_string}: not a valid JSON object: {exc}")
                if not isinstance(parsed, dict):
                    parser.error(f"{option_string}: expected a JSON object")
                setattr(namespace, self.dest, parsed)
                return
            bad = [item for item in values if ":" not in item or item.startswith(":")]
            if bad:
                parser.error(f"{option_string}: expected key:value pairs or a JSON object, got {bad[0]!r}")
            try:
                super().__call__(parser, namespace, values, option_string)
            except Exception as exc:  # noqa: BLE001  (StoreDict evaluates the values)
                parser.error(f"{option_string}: cannot read {' '.join(values)!r}: {exc}")

    return EnvKwargsAction


def add_env_kwargs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--env-kwargs",
        nargs="+",
        action=_env_kwargs_action(),
        default=None,
        help="env constructor overrides: k:v pairs (rl-zoo3 style) or one JSON object",
    )


def check_out_folder(path: str | None) -> None:
    """Refuse an output path under a file before any work is done."""
    if path is None:
        return
    for parent in Path(path).absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"cannot write {path}: {parent} is a file, not a folder")
            return
