"""Shared test set-up: one torch thread (small networks are several times faster on 2 cores)."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import torch  # noqa: E402

torch.set_num_threads(1)
