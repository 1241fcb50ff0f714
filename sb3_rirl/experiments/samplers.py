"""optuna samplers for rl-zoo3's ``-optimize`` with our algorithms, and the shared study of several workers.

:func:`register_samplers` (called by ``sb3_rirl.experiments.zoo.register``) fills rl-zoo3's
``HYPERPARAMS_SAMPLER`` / ``HYPERPARAMS_CONVERTER`` for every name in ``sb3_rirl.algos.ALGOS``:

- the host's settings come from rl-zoo3's own sampler: its ``ppo_lstm`` one (= its PPO one) for the recurrent
  algorithms (``rirl``, ``rirl_tuned``, ``ppo_lstm``), its ``ppo`` one for the others (``iadrl``, ``iadrl_tuned``,
  ``gail``, ``ppo``): ``n_steps``, ``batch_size``, ``gamma``, ``gae_lambda``, ``learning_rate``, ``ent_coef``,
  ``clip_range``, ``n_epochs``, ``max_grad_norm``, the actor/critic ``net_arch`` and ``activation_fn``;
- the adversarial algorithms add :func:`sample_adversarial`: ``mu`` (not for GAIL, where it is 0),
  ``reward_form`` and the discriminator's size, learning rate and gradient penalty (its LSTM size only when
  the entry's ``discriminator_class``, or the algorithm's own D, is recurrent).

The sampled ``policy_kwargs`` / ``discriminator_kwargs`` *update* the YAML entry's mappings instead of
replacing them (:func:`merge_nested`), so a trial keeps e.g. the policy's ``lstm_hidden_size`` and
``ortho_init`` or D's ``window_length``; every top-level key the sampler does not draw (``demonstrations``,
``n_envs``, ``normalize``, the BC options, ...) is the YAML's, as in rl-zoo3. Our ExperimentManager passes
the entry in with :func:`fixed_hyperparameters` around each trial; without it (a sampler called directly)
the sampled mappings are returned as they are, like rl-zoo3's. The converters rebuild exactly the sampled
settings from a finished trial's ``params`` (``--trial-id``; :func:`apply_trial` merges them the same way).

Shared studies. rl-zoo3 opens ``--storage URL --study-name S`` with ``load_if_exists=True``, so workers
started with the same URL and name share one study. Workers that start at the same moment on a new RDB
(sqlite file, PostgreSQL, MySQL) race to create optuna's tables and fail with "table ... already exists"
or a unique-constraint error; :func:`create_shared_study` creates the study first, retrying until one
worker has made the tables, and the others load it.
"""

from __future__ import annotations

import contextlib
import contextvars
import random
import time
from collections.abc import Callable, Iterator, Mapping
from typing import Any, Literal

import optuna

from sb3_rirl.algos import ADVERSARIAL_ALGOS, ALGOS
from sb3_rirl.gail import GAIL
from sb3_rirl.gail_recurrent import REWARD_FORMS, AdversarialMixin, resolve_discriminator_class

__all__ = [
    "DISC_GRADIENT_PENALTIES",
    "DISC_LSTM_SIZES",
    "DISC_NET_ARCH",
    "NESTED_KEYS",
    "apply_trial",
    "create_shared_study",
    "fixed_hyperparameters",
    "make_converter",
    "make_sampler",
    "merge_nested",
    "register_samplers",
    "sample_adversarial",
]

Sampler = Callable[[optuna.Trial, int, int, dict], dict[str, Any]]

#: D's hidden layers (``discriminator_kwargs["net_arch"]``), by the name the trial records
DISC_NET_ARCH: dict[str, list[int]] = {"small": [64, 64], "medium": [128, 128], "large": [256, 256]}
#: the recurrent D's LSTM units (``discriminator_kwargs["lstm_hidden_size"]``)
DISC_LSTM_SIZES: tuple[int, ...] = (64, 128, 256)
#: weights of D's gradient penalty (``discriminator_kwargs["gradient_penalty"]``; 0: none)
DISC_GRADIENT_PENALTIES: tuple[float, ...] = (0.0, 1.0, 10.0)
#: mappings a trial updates key by key instead of replacing
NESTED_KEYS: tuple[str, ...] = ("policy_kwargs", "discriminator_kwargs")


def sample_adversarial(trial: optuna.Trial, *, recurrent: bool, with_mu: bool) -> dict[str, Any]:
    """The adversarial settings of a trial: ``mu`` in [0, 1] (``with_mu``), ``reward_form``, and
    ``discriminator_kwargs`` with ``net_arch``, ``learning_rate`` (log-uniform in [1e-5, 1e-3]),
    ``gradient_penalty`` and, for a ``recurrent`` D, ``lstm_hidden_size``."""
    params: dict[str, Any] = {}
    if with_mu:
        params["mu"] = trial.suggest_float("mu", 0.0, 1.0)
    params["reward_form"] = trial.suggest_categorical("reward_form", list(REWARD_FORMS))
    disc: dict[str, Any] = {
        "net_arch": list(DISC_NET_ARCH[trial.suggest_categorical("disc_net_arch", list(DISC_NET_ARCH))]),
        "learning_rate": trial.suggest_float("disc_learning_rate", 1e-5, 1e-3, log=True),
        "gradient_penalty": trial.suggest_categorical("disc_gradient_penalty", list(DISC_GRADIENT_PENALTIES)),
    }
    if recurrent:
        disc["lstm_hidden_size"] = trial.suggest_categorical("disc_lstm_hidden_size", list(DISC_LSTM_SIZES))
    params["discriminator_kwargs"] = disc
    return params


# ------------------------------------------------------------------------------------- the YAML entry
_FIXED: contextvars.ContextVar[Mapping[str, Any] | None] = contextvars.ContextVar(
    "sb3_rirl_fixed_hyperparameters", default=None
)


@contextlib.contextmanager
def fixed_hyperparameters(hyperparams: Mapping[str, Any]) -> Iterator[None]:
    """Within it (in this thread), our samplers merge their mappings into ``hyperparams``' (the
    preprocessed YAML entry of the trial's experiment)."""
    token = _FIXED.set(hyperparams)
    try:
        yield
    finally:
        _FIXED.reset(token)


def merge_nested(fixed: Mapping[str, Any], sampled: Mapping[str, Any]) -> dict[str, Any]:
    """``sampled`` with its :data:`NESTED_KEYS` mappings laid over ``fixed``'s (the sampled keys win)."""
    merged = dict(sampled)
    for key in NESTED_KEYS:
        if isinstance(sampled.get(key), Mapping) and isinstance(fixed.get(key), Mapping):
            merged[key] = {**fixed[key], **sampled[key]}
    return merged


def _eval_mapping(key: str, value: Any) -> Any:
    """A YAML string mapping as rl-zoo3 (``policy_kwargs``: eval'd in ``rl_zoo3.exp_manager``'s namespace)
    or :func:`~sb3_rirl.experiments.zoo.translate_adversarial` (``discriminator_kwargs``) reads it."""
    if not isinstance(value, str):
        return value
    if key == "policy_kwargs":
        import rl_zoo3.exp_manager

        return eval(value, dict(vars(rl_zoo3.exp_manager)))  # noqa: S307 - rl-zoo3's own trust model
    return eval(value, {"dict": dict})  # noqa: S307 - as translate_adversarial


def apply_trial(hyperparams: Mapping[str, Any], trial_params: Mapping[str, Any]) -> dict[str, Any]:
    """The YAML entry ``hyperparams`` with a trial's converted settings, merged as in the trial itself."""
    fixed = {
        k: _eval_mapping(k, hyperparams[k]) for k in NESTED_KEYS if k in hyperparams and k in trial_params
    }
    return {**hyperparams, **merge_nested(fixed, trial_params)}


# ------------------------------------------------------------------------------------ samplers by name
def _parts(algo: str) -> tuple[str, type[AdversarialMixin] | None]:
    """rl-zoo3's sampler for the host of ``algo``, and its adversarial class (None if it has no D)."""
    from sb3_contrib import RecurrentPPO

    cls = ALGOS[algo]
    host = "ppo_lstm" if issubclass(cls, RecurrentPPO) else "ppo"
    if algo not in ADVERSARIAL_ALGOS:
        return host, None
    assert issubclass(cls, AdversarialMixin)
    return host, cls


def _adversarial_options(cls: type[AdversarialMixin], entry: Mapping[str, Any]) -> dict[str, bool]:
    """:func:`sample_adversarial`'s options for ``cls`` under the YAML ``entry``: its ``discriminator_class``
    (if set) decides whether D is recurrent, as it does in the model."""
    d_class = resolve_discriminator_class(entry.get("discriminator_class"), cls.discriminator_class)
    return {"recurrent": d_class.is_recurrent, "with_mu": not issubclass(cls, GAIL)}


def make_sampler(algo: str, host_samplers: Mapping[str, Sampler]) -> Sampler:
    """The sampler of ``algo`` (a name of ``ALGOS``): ``host_samplers[host]`` (rl-zoo3's) plus the
    adversarial settings, merged into the entry given by :func:`fixed_hyperparameters` (whose
    ``discriminator_class`` picks the D keys drawn)."""
    host, adversarial = _parts(algo)
    base = host_samplers[host]

    def sample(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
        params = dict(base(trial, n_actions, n_envs, additional_args))
        fixed = _FIXED.get()
        if adversarial is not None:
            params.update(sample_adversarial(trial, **_adversarial_options(adversarial, fixed or {})))
        return params if fixed is None else merge_nested(fixed, params)

    sample.__name__ = sample.__qualname__ = f"sample_{algo}_params"
    return sample


def make_converter(algo: str, host_samplers: Mapping[str, Sampler]) -> Callable[[dict], dict[str, Any]]:
    """``trial.params`` -> the settings :func:`make_sampler`'s sampler drew for them (replayed through an
    ``optuna.trial.FixedTrial``, so sampler and converter cannot disagree); not merged. D's kind is read
    from the trial: its LSTM size was drawn if and only if D was recurrent."""
    sample = make_sampler(algo, host_samplers)

    def convert(sampled_params: dict[str, Any]) -> dict[str, Any]:
        entry = {}
        if algo in ADVERSARIAL_ALGOS:
            entry["discriminator_class"] = "lstm" if "disc_lstm_hidden_size" in sampled_params else "mlp"
        with fixed_hyperparameters(entry):
            return sample(optuna.trial.FixedTrial(dict(sampled_params)), 0, 1, {})  # type: ignore[arg-type]

    convert.__name__ = convert.__qualname__ = f"convert_{algo}_params"
    return convert


def register_samplers(samplers: dict[str, Any], converters: dict[str, Any]) -> None:
    """Our sampler and converter for every name in ``ALGOS`` into rl-zoo3's dicts (idempotent: the host
    samplers are rl-zoo3's own ``ppo`` / ``ppo_lstm`` ones, kept aside at the first call)."""
    import rl_zoo3.hyperparams_opt as zoo_opt

    hosts = {"ppo": zoo_opt.sample_ppo_params, "ppo_lstm": zoo_opt.sample_ppo_lstm_params}
    for algo in ALGOS:
        samplers[algo] = make_sampler(algo, hosts)
        converters[algo] = make_converter(algo, hosts)


# ---------------------------------------------------------------------------------------- shared study
def create_shared_study(
    storage: str, study_name: str, direction: Literal["minimize", "maximize"] = "maximize", attempts: int = 20
) -> optuna.Study:
    """Create (or load) the study ``study_name`` in the RDB ``storage``, retrying while other workers
    create optuna's tables at the same moment (a ``.log`` journal file needs no retry: it is locked)."""
    import sqlalchemy.exc

    for attempt in range(attempts):
        try:
            return optuna.create_study(
                storage=storage, study_name=study_name, direction=direction, load_if_exists=True
            )
        except (sqlalchemy.exc.SQLAlchemyError, optuna.exceptions.StorageInternalError):
            if attempt == attempts - 1:
                raise
            time.sleep(0.1 + random.random() * 0.4)  # noqa: S311 - jitter, not cryptography
    raise AssertionError("unreachable")
