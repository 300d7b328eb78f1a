"""The type and range of every hyperparameter an ``algos.<algo>`` section may set, checked before anything is built.

:data:`HYPERPARAMETER_RULES` holds one rule per key that SACL, SAC or DDPG accepts (their
constructors' arguments, less the keys evsafe sets itself, plus evsafe's own ``net_arch``,
``cost_penalty_mu``, ``action_noise_sigma`` and ``cost_limit_fraction``). A rule is a short
description of what the algorithm accepts and a predicate; :func:`check_hyperparameters` raises one
``ValueError`` that names the key, the value and what is accepted. The ranges are those of the
constructors (SB3's SAC / DDPG, :class:`~evsafe.algos.SACLagrangian`, its policy and its Lagrange
multiplier); where a constructor would accept a value that cannot train (``batch_size: 0``), the
rule refuses it too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from evsafe.algos.lagrange import LAMBDA_MODELS, LAMBDA_UPDATES
from evsafe.algos.sac_lagrangian import CONSTRAINT_ESTIMATES, EPISODE_ENDS


@dataclass(frozen=True)
class Rule:
    """What one hyperparameter accepts: ``accepts(value)`` is ``True`` for a good value.

    :param expected: the accepted values in words, for the error message
    :param accepts: the predicate
    """

    expected: str
    accepts: Callable[[Any], bool]


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def integer(low: int, high: int | None = None) -> Rule:
    """An int in ``[low, high]`` (``high=None``: no upper bound)."""
    words = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
    return Rule(words, lambda v: _is_int(v) and v >= low and (high is None or v <= high))


def number(low: float, high: float | None = None, *, low_open: bool = False, high_open: bool = False) -> Rule:
    """A finite number in the interval from ``low`` to ``high`` (open or closed at each end)."""
    left, right = ("(" if low_open else "["), (")" if high_open else "]")
    words = f"a finite number {'>' if low_open else '>='} {low:g}" if high is None else f"a number in {left}{low:g}, {high:g}{right}"

    def accepts(v: Any) -> bool:
        if not _is_number(v):
            return False
        above = v > low if low_open else v >= low
        below = high is None or (v < high if high_open else v <= high)
        return above and below

    return Rule(words, accepts)


def boolean() -> Rule:
    return Rule("true or false", lambda v: isinstance(v, bool))


def choice(*options: Any) -> Rule:
    return Rule("one of " + ", ".join(repr(o) for o in options), lambda v: isinstance(v, str) and v in options)


def optional(rule: Rule) -> Rule:
    """``rule`` or ``None`` (YAML ``null``)."""
    return Rule(f"{rule.expected}, or null", lambda v: v is None or rule.accepts(v))


def either(*rules: Rule) -> Rule:
    return Rule(" or ".join(r.expected for r in rules), lambda v: any(r.accepts(v) for r in rules))


def layers() -> Rule:
    """Hidden layer sizes: a non-empty list of positive ints."""
    return Rule("a non-empty list of positive integers (hidden layer sizes)",
                lambda v: isinstance(v, list) and len(v) > 0 and all(_is_int(n) and n > 0 for n in v))


def mapping() -> Rule:
    return Rule("a mapping (or null)", lambda v: v is None or isinstance(v, Mapping))


def _train_freq(v: Any) -> bool:
    """SB3's ``train_freq``: an int >= 1, or ``[n, "step" | "episode"]``."""
    if _is_int(v):
        return v >= 1
    return (isinstance(v, (list, tuple)) and len(v) == 2 and _is_int(v[0]) and v[0] >= 1
            and v[1] in ("step", "episode"))


def _auto_or_positive(v: Any) -> bool:
    """SAC's ``ent_coef``: a number > 0, ``"auto"`` or ``"auto_<initial value > 0>"``."""
    if _is_number(v):
        return v > 0
    if not isinstance(v, str) or not v.startswith("auto"):
        return False
    if v == "auto":
        return True
    try:
        return v.startswith("auto_") and float(v[5:]) > 0
    except ValueError:
        return False


#: One rule per hyperparameter key an ``algos.<algo>`` section may set (see the module docstring).
HYPERPARAMETER_RULES: dict[str, Rule] = {
    # SB3 off-policy algorithms (SAC, DDPG; SACL inherits SAC's)
    "learning_rate": number(0.0, low_open=True),
    "buffer_size": integer(1),
    "learning_starts": integer(0),
    "batch_size": integer(1),
    "tau": number(0.0, 1.0, low_open=True),
    "gamma": number(0.0, 1.0),
    "train_freq": Rule('an integer >= 1, or [n, "step" | "episode"]', _train_freq),
    "gradient_steps": Rule("an integer >= 1, or -1 (as many as env steps)", lambda v: _is_int(v) and (v >= 1 or v == -1)),
    "replay_buffer_kwargs": mapping(),
    "optimize_memory_usage": boolean(),
    "n_steps": integer(1),
    "policy_kwargs": mapping(),
    "stats_window_size": integer(1),
    # SAC (and SACL)
    "ent_coef": Rule('a number > 0, "auto" or "auto_<initial value>"', _auto_or_positive),
    "target_update_interval": integer(1),
    "target_entropy": either(Rule("a finite number", _is_number), choice("auto")),
    "use_sde": boolean(),
    "sde_sample_freq": Rule("an integer >= 1, or -1 (only at the start of a rollout)", lambda v: _is_int(v) and (v >= 1 or v == -1)),
    "use_sde_at_warmup": boolean(),
    # evsafe's own keys
    "net_arch": layers(),
    "cost_penalty_mu": number(0.0),
    "action_noise_sigma": number(0.0),
    "cost_limit_fraction": optional(number(0.0)),
    # SACLagrangian (evsafe.algos.sac_lagrangian, evsafe.algos.lagrange)
    "cost_limit": optional(number(0.0)),
    "cost_key": Rule("a non-empty string (the info key of the step cost)", lambda v: isinstance(v, str) and len(v) > 0),
    "gamma_c": optional(number(0.0, 1.0, high_open=True)),
    "constraint_estimate": choice(*CONSTRAINT_ESTIMATES),
    "cost_window_episodes": integer(1),
    "episode_length_steps": optional(integer(1)),
    "episode_end": choice(*EPISODE_ENDS),
    "lambda_model": choice(*LAMBDA_MODELS),
    "lambda_net_arch": optional(layers()),
    "lambda_init": number(0.0),
    "lambda_lr": number(0.0, low_open=True),
    "lambda_max": optional(number(0.0)),
    "lambda_update": choice(*LAMBDA_UPDATES),
    "pid_kp": number(0.0),
    "pid_ki": number(0.0),
    "pid_kd": number(0.0),
    "lambda_update_interval": integer(1),
    "lambda_warmup_steps": integer(0),
    "rescale_actor_loss": boolean(),
    "fast_update": boolean(),
}


def check_hyperparameters(params: Mapping[str, Any], where: str) -> None:
    """Check each value of ``params`` (keys already known to be accepted) against its rule.

    :param params: an ``algos.<algo>`` mapping
    :param where: the section's name for the message, e.g. ``"algos.sac"`` (or ``"file.yaml: algos.sac"``)
    :raises ValueError: naming ``<where>.<key>``, the value and what the algorithm accepts
    """
    for key, value in params.items():
        rule = HYPERPARAMETER_RULES.get(key)
        if rule is None:
            raise ValueError(f"{where}.{key}: no type rule for this hyperparameter (evsafe.training.hyperparameters)")
        if not rule.accepts(value):
            raise ValueError(f"{where}.{key}: expected {rule.expected}, got {value!r}")
