"""``python -m sb3_rirl.demos``: record demonstrations from the command line (``rirl demos``)."""

from sb3_rirl.experiments.demos_cli import main

raise SystemExit(main())
