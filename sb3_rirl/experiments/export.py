"""ONNX export of the actor of a recurrent (LSTM) policy, for deployment without PyTorch (cf. ML-Agents).

The graph is one step of the deterministic actor of an sb3-contrib ``RecurrentActorCriticPolicy`` (the
policy of ``RecurrentPPO`` and of its subclasses ``RIRL``, ``IADRL``), with the LSTM state explicit:

    obs, h_in, c_in, episode_start  ->  action, h_out, c_out

* ``obs``: ``(batch, *obs_shape)`` float32 for Box / MultiBinary observations, ``(batch,)`` int64 for
  Discrete, ``(batch, k)`` int64 for MultiDiscrete. Preprocessing is in the graph as in
  ``policy.extract_features`` (float cast, /255 for images, one-hot encodings), then the actor's features
  extractor. VecNormalize's observation normalisation is *not* in the graph (see
  :func:`read_obs_normalization`).
* ``h_in``, ``c_in``: ``(n_lstm_layers, batch, lstm_hidden_size)`` float32, the actor LSTM state in
  sb3-contrib's layout (the ``state`` tuple of ``model.predict``); zeros at the start.
* ``episode_start``: ``(batch,)`` float32, 1.0 on an episode's first step: the state is multiplied by
  ``1 - episode_start`` before the LSTM, as sb3-contrib does.
* ``action``: ``predict(..., deterministic=True)``'s action. Discrete: int64 ``(batch,)`` (argmax);
  MultiDiscrete: int64 ``(batch, k)``; MultiBinary: float32 (rounded probabilities); Box: float32
  ``(batch, *action_shape)``, the Gaussian mean, **clipped to the action space bounds in the graph** (as
  ``predict`` does in numpy afterwards) unless ``clip_actions=False``; with ``squash_output`` (gSDE) the
  graph applies tanh and rescales to the bounds instead, as ``predict`` does.
* ``h_out``, ``c_out``: the new state, to feed back as ``h_in``, ``c_in`` on the next step.

Only the actor is exported: the value head and any critic LSTM (``enable_critic_lstm``) are left out; with
``shared_lstm`` the actor LSTM is the shared one. The batch axis is dynamic. Dict observation spaces
(``MultiInputLstmPolicy``) and non-recurrent policies are refused with a ``ValueError``.
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import os
import pickle
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from torch import nn

__all__ = [
    "DEFAULT_OPSET",
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "RecurrentActor",
    "build_parser",
    "export_onnx",
    "find_model_file",
    "load_policy",
    "main",
    "read_obs_normalization",
    "run",
]

#: graph input and output names, in order
INPUT_NAMES = ("obs", "h_in", "c_in", "episode_start")
OUTPUT_NAMES = ("action", "h_out", "c_out")
#: ONNX opset used when none is given (onnxruntime >= 1.14 runs it)
DEFAULT_OPSET = 17
_MIN_OPSET = 14
# the TorchScript exporter used here (the dynamo exporter needs onnxscript) goes up to opset 20
_MAX_OPSET = int(getattr(getattr(th.onnx, "_constants", None), "ONNX_TORCHSCRIPT_EXPORTER_MAX_OPSET", 20))

_OBS_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)
_ACTION_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)


def _not_recurrent(name: str) -> ValueError:
    return ValueError(
        f"cannot export {name}: export_onnx needs a recurrent (LSTM) policy, an sb3-contrib "
        "RecurrentActorCriticPolicy (RecurrentPPO, RIRL, IADRL); a feed-forward policy has no LSTM state"
    )


def _check_policy(policy: Any) -> RecurrentActorCriticPolicy:
    if not isinstance(policy, RecurrentActorCriticPolicy):
        raise _not_recurrent(type(policy).__name__)
    obs_space, action_space = policy.observation_space, policy.action_space
    if isinstance(obs_space, spaces.Dict):
        raise ValueError(
            "cannot export a policy with a Dict observation space (MultiInputLstmPolicy): only Box, Discrete, "
            "MultiDiscrete and MultiBinary observations are supported"
        )
    if not isinstance(obs_space, _OBS_SPACES):
        raise ValueError(f"cannot export a policy with observation space {obs_space}: unsupported space type")
    if not isinstance(action_space, _ACTION_SPACES):
        raise ValueError(f"cannot export a policy with action space {action_space}: unsupported space type")
    lstm = policy.lstm_actor
    if lstm.batch_first or lstm.bidirectional or lstm.proj_size:
        raise ValueError(
            "cannot export an actor LSTM built with batch_first, bidirectional or proj_size "
            "(sb3-contrib's recurrent policies do not use them)"
        )
    return policy


class RecurrentActor(nn.Module):
    """One step of a recurrent policy's deterministic actor: ``obs, h_in, c_in, episode_start -> action,
    h_out, c_out`` (the exported graph; shares the policy's modules, adds no parameters)."""

    # the action bounds, buffers registered for Box action spaces only
    low: th.Tensor
    high: th.Tensor

    def __init__(self, policy: RecurrentActorCriticPolicy, clip_actions: bool = True) -> None:
        super().__init__()
        policy = _check_policy(policy)
        self.observation_space = policy.observation_space
        self.action_space = policy.action_space
        self.normalize_images = policy.normalize_images
        self.features_extractor = policy.pi_features_extractor
        self.lstm = policy.lstm_actor
        self.mlp_extractor = policy.mlp_extractor
        self.action_net = policy.action_net
        self.squash_output = bool(policy.squash_output)
        self.clip_actions = clip_actions
        if isinstance(self.action_space, spaces.Box):
            self.register_buffer(
                "low", th.as_tensor(self.action_space.low, dtype=th.float32), persistent=False
            )
            self.register_buffer(
                "high", th.as_tensor(self.action_space.high, dtype=th.float32), persistent=False
            )

    def forward(
        self, obs: th.Tensor, h_in: th.Tensor, c_in: th.Tensor, episode_start: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """The deterministic action and the next LSTM state (shapes in :mod:`sb3_rirl.experiments.export`)."""
        features = self.features_extractor(preprocess_obs(obs, self.observation_space, self.normalize_images))
        keep = (1.0 - episode_start).view(1, -1, 1)
        out, (h_out, c_out) = self.lstm(features.unsqueeze(0), (keep * h_in, keep * c_in))
        latent = self.mlp_extractor.forward_actor(out.squeeze(0))
        return self._action(self.action_net(latent)), h_out, c_out

    def _action(self, net_out: th.Tensor) -> th.Tensor:
        space = self.action_space
        if isinstance(space, spaces.Discrete):
            return th.argmax(th.softmax(net_out, dim=1), dim=1)  # Categorical.mode
        if isinstance(space, spaces.MultiDiscrete):
            splits = th.split(net_out, [int(n) for n in space.nvec], dim=1)
            return th.stack([th.argmax(th.softmax(s, dim=1), dim=1) for s in splits], dim=1)
        if isinstance(space, spaces.MultiBinary):
            return th.round(th.sigmoid(net_out)).reshape((-1, *space.shape))  # Bernoulli.mode
        assert isinstance(space, spaces.Box), f"unexpected action space {space}"  # see _check_policy
        if self.squash_output:  # gSDE's tanh, then predict's unscale_action
            net_out = self.low + 0.5 * (th.tanh(net_out) + 1.0) * (self.high - self.low)
        elif self.clip_actions:  # predict's np.clip
            net_out = th.maximum(th.minimum(net_out, self.high), self.low)
        return net_out.reshape((-1, *space.shape))

    def example_inputs(self, batch: int = 1) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """Zero inputs of the right shapes and dtypes for a batch of ``batch``."""
        space = self.observation_space
        if isinstance(space, spaces.Discrete):
            obs = th.zeros((batch,), dtype=th.int64)
        elif isinstance(space, spaces.MultiDiscrete):
            obs = th.zeros((batch, len(space.nvec)), dtype=th.int64)
        else:
            assert isinstance(space, (spaces.Box, spaces.MultiBinary)), (
                f"unexpected observation space {space}"
            )
            obs = th.zeros((batch, *space.shape), dtype=th.float32)
        state = th.zeros((self.lstm.num_layers, batch, self.lstm.hidden_size), dtype=th.float32)
        return obs, state, state.clone(), th.zeros((batch,), dtype=th.float32)


def find_model_file(path: str | os.PathLike, env_id: str | None = None) -> Path:
    """The model file at ``path``, as the evaluation tooling finds it
    (:func:`sb3_rirl.experiments.evaluation.find_model`); a folder needs ``env_id``."""
    from sb3_rirl.experiments.evaluation import find_model

    if Path(path).is_dir() and env_id is None:
        raise ValueError(f"{path} is a folder: pass env_id (--env) to pick the model in it")
    return find_model(path, env_id or "")


def load_policy(path: str | os.PathLike, env_id: str | None = None) -> RecurrentActorCriticPolicy:
    """The policy of a model saved by SB3 (any algorithm: RecurrentPPO, RIRL, IADRL, ...), on the CPU.

    ``path`` is a ``.zip`` or, with ``env_id``, a run folder (:func:`find_model_file`). Only the policy is
    rebuilt (from the saved class, spaces and ``policy_kwargs``), so the algorithm need not be named and no
    environment is made.
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    model_path = find_model_file(path, env_id)
    try:
        data, params, _ = load_from_zip_file(model_path, device="cpu", print_system_info=False)
    except Exception as err:  # noqa: BLE001  (not a zip, no data entry, ...)
        raise ValueError(f"{model_path} is not a model saved by Stable-Baselines3: {err}") from err
    data = data or {}
    policy_class = data.get("policy_class")
    if not isinstance(policy_class, type) or "policy" not in params:
        raise ValueError(f"cannot read the policy of {model_path} (no policy class or weights saved)")
    if not issubclass(policy_class, RecurrentActorCriticPolicy):
        raise _not_recurrent(f"{model_path} ({policy_class.__name__})")
    policy = policy_class(
        data["observation_space"],
        data["action_space"],
        lambda _: 0.0,
        use_sde=bool(data.get("use_sde", False)),
        **(data.get("policy_kwargs") or {}),
    )
    # cast: SB3 annotates the params as tensors; each is a module's state dict
    policy.load_state_dict(cast(dict[str, th.Tensor], params["policy"]))
    return policy.to("cpu").eval()


def _as_policy(model_or_policy: Any) -> RecurrentActorCriticPolicy:
    if isinstance(model_or_policy, (str, os.PathLike)):
        return load_policy(model_or_policy)
    return _check_policy(getattr(model_or_policy, "policy", model_or_policy))


def export_onnx(
    model_or_policy: Any,
    path: str | os.PathLike,
    opset: int | None = None,
    *,
    clip_actions: bool = True,
) -> Path:
    """Write the deterministic actor of a recurrent policy to ``path`` as ONNX and return the path.

    :param model_or_policy: a ``RecurrentPPO`` / ``RIRL`` / ... model, its ``RecurrentActorCriticPolicy``,
        or the path of a saved model ``.zip`` (:func:`load_policy`)
    :param path: the ``.onnx`` file to write (folders are created)
    :param opset: ONNX opset (default :data:`DEFAULT_OPSET`; 14 to 20)
    :param clip_actions: clip Box actions to the action space bounds in the graph, as ``predict`` does
    :raises ValueError: a policy that cannot be exported (not recurrent, Dict observations, ...) or a bad opset
    :raises ImportError: the ``onnx`` package (which torch's exporter needs) is not installed
    """
    if importlib.util.find_spec("onnx") is None:
        raise ImportError("exporting to ONNX needs the onnx package: pip install onnx onnxruntime")
    opset = DEFAULT_OPSET if opset is None else int(opset)
    if not _MIN_OPSET <= opset <= _MAX_OPSET:
        raise ValueError(f"opset must be between {_MIN_OPSET} and {_MAX_OPSET}, got {opset}")
    policy = _as_policy(model_or_policy)
    if policy.device.type != "cpu":  # export a CPU copy, the model stays where it is
        policy = copy.deepcopy(policy).to("cpu")
    actor = RecurrentActor(policy, clip_actions=clip_actions)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    batch = {0: "batch"}
    dynamic_axes = {
        "obs": batch,
        "h_in": {1: "batch"},
        "c_in": {1: "batch"},
        "episode_start": batch,
        "action": batch,
        "h_out": {1: "batch"},
        "c_out": {1: "batch"},
    }
    was_training = policy.training
    policy.set_training_mode(False)
    try:
        with warnings.catch_warnings(), th.no_grad():
            # the TorchScript exporter's deprecation notice, nn.LSTM's shape checks traced as constants and
            # its batch-size hint (the initial states are graph inputs, which is what it asks for)
            warnings.simplefilter("ignore", DeprecationWarning)
            warnings.simplefilter("ignore", th.jit.TracerWarning)
            warnings.filterwarnings("ignore", message=".*LSTM can cause an error.*", category=UserWarning)
            th.onnx.export(
                actor,
                actor.example_inputs(batch=2),
                str(path),
                dynamo=False,
                input_names=list(INPUT_NAMES),
                output_names=list(OUTPUT_NAMES),
                dynamic_axes=dynamic_axes,
                opset_version=opset,
                do_constant_folding=True,
            )
    finally:
        policy.set_training_mode(was_training)
    return path


def read_obs_normalization(vecnormalize_pkl: str | os.PathLike) -> dict[str, np.ndarray] | None:
    """The observation statistics of a saved ``VecNormalize`` (``vecnormalize.pkl``), which the graph
    leaves out: ``mean``, ``var``, ``epsilon``, ``clip_obs``, to apply as
    ``np.clip((obs - mean) / np.sqrt(var + epsilon), -clip_obs, clip_obs)``; ``None`` when it did not
    normalise observations (``norm_obs=False``)."""
    with open(vecnormalize_pkl, "rb") as file:
        vec = pickle.load(file)
    if not getattr(vec, "norm_obs", False):
        return None
    rms = vec.obs_rms
    if isinstance(rms, dict):
        raise ValueError(
            f"{vecnormalize_pkl} normalises Dict observations, which export_onnx does not support"
        )
    return {
        "mean": np.asarray(rms.mean, dtype=np.float64),
        "var": np.asarray(rms.var, dtype=np.float64),
        "epsilon": np.asarray(vec.epsilon, dtype=np.float64),
        "clip_obs": np.asarray(vec.clip_obs, dtype=np.float64),
    }


def _find_vecnormalize(model: str, env_id: str | None) -> Path | None:
    model_path = find_model_file(model, env_id)
    candidates = [model_path.parent / "vecnormalize.pkl"]
    if env_id:
        candidates.insert(0, model_path.parent / env_id / "vecnormalize.pkl")
    return next((p for p in candidates if p.is_file()), None)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The ``rirl export`` arguments, added to ``parser`` (a new one if ``None``)."""
    if parser is None:
        parser = argparse.ArgumentParser(
            prog="rirl export", description="export the deterministic actor of a recurrent model to ONNX"
        )
    parser.add_argument("model", help="a saved model .zip (or, with --env, an rl-zoo3 run folder)")
    parser.add_argument("--onnx", required=True, help="the .onnx file to write")
    parser.add_argument("--opset", type=int, default=None, help=f"ONNX opset (default {DEFAULT_OPSET})")
    parser.add_argument("--env", default=None, help="environment id, to find the model in a run folder")
    parser.add_argument(
        "--no-clip", action="store_true", help="Box actions: output the raw mean, not clipped to the bounds"
    )
    parser.add_argument(
        "--vecnormalize",
        default=None,
        help="VecNormalize statistics to save as <onnx>.obs_norm.npz (default: a vecnormalize.pkl found "
        "next to the model, as rl-zoo3 saves it)",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    """``rirl export`` on parsed arguments (see :func:`build_parser`)."""
    out = export_onnx(load_policy(args.model, args.env), args.onnx, args.opset, clip_actions=not args.no_clip)
    print(f"wrote {out}: inputs {', '.join(INPUT_NAMES)} -> outputs {', '.join(OUTPUT_NAMES)}")
    stats_path = Path(args.vecnormalize) if args.vecnormalize else _find_vecnormalize(args.model, args.env)
    if stats_path is not None:
        stats = read_obs_normalization(stats_path)
        if stats is None:
            print(f"{stats_path}: no observation normalisation (norm_obs=False)")
        else:
            npz = out.with_suffix(".obs_norm.npz")
            # cast: numpy's stub also types the ``**kwds`` against ``allow_pickle: bool``
            np.savez(npz, **cast(dict[str, Any], stats))
            print(
                f"wrote {npz} from {stats_path}: normalise observations before the graph, "
                "np.clip((obs - mean) / np.sqrt(var + epsilon), -clip_obs, clip_obs)"
            )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``rirl export MODEL --onnx OUT.onnx [--opset N] [--env ID] [--no-clip] [--vecnormalize PKL]``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (ValueError, FileNotFoundError, ImportError) as err:
        print(f"rirl export: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
