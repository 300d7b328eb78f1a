"""Speed-only mechanics of :class:`~evsafe.algos.SACLagrangian`'s update, kept out of the algorithm.

Nothing here changes what an update computes; each helper does the plain PyTorch / SB3 operation
with fewer kernel calls or less autograd work. ``SACLagrangian(fast_update=True)`` (the default)
uses them; ``fast_update=False`` runs the plain operations instead, which the tests compare
(tests/test_algos_fast_update.py: equal weights after the same gradient steps, to float rounding).

* :func:`fused_adam_available` / :func:`with_fused_adam`: PyTorch's fused Adam kernel for the
  policy, temperature and multiplier optimisers (the same Adam step).
* :func:`frozen` with :func:`trainable_params_except`: the actor loss differentiates through the
  critics only to reach the actor, so the critics' own weight gradients are not computed (SB3's
  SAC computes and then discards them).
* :func:`lerp_`: Polyak averaging of all critic targets in one multi-tensor ``lerp`` call (SB3's
  ``polyak_update`` loops in Python).
* :func:`set_entropy_gradient`: the temperature loss's gradient set directly (the number autograd
  would give, without building its graph).
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch as th


@functools.cache
def fused_adam_available(device_type: str) -> bool:
    """Whether ``torch.optim.Adam(fused=True)`` steps on ``device_type`` (CPU needs PyTorch >= 2.4)."""
    try:
        param = th.zeros(1, device=device_type, requires_grad=True)
        param.grad = th.zeros_like(param)
        th.optim.Adam([param], fused=True).step()
    except (RuntimeError, TypeError, ValueError):
        return False
    return True


def with_fused_adam(policy_kwargs: dict[str, Any], device_type: str) -> dict[str, Any]:
    """``policy_kwargs`` with ``optimizer_kwargs["fused"] = True`` where that is supported and not overridden."""
    policy_kwargs = dict(policy_kwargs)
    optimizer_class = policy_kwargs.get("optimizer_class", th.optim.Adam)
    optimizer_kwargs = dict(policy_kwargs.get("optimizer_kwargs") or {})
    if (
        optimizer_class in (th.optim.Adam, th.optim.AdamW)
        and not {"fused", "foreach", "differentiable"} & optimizer_kwargs.keys()
        and fused_adam_available(device_type)
    ):
        policy_kwargs["optimizer_kwargs"] = {**optimizer_kwargs, "fused": True}
    return policy_kwargs


def trainable_params_except(modules: tuple[th.nn.Module, ...], keep: th.nn.Module) -> list[th.nn.Parameter]:
    """Parameters of ``modules`` that require gradients, without those that also belong to ``keep``."""
    kept = {id(p) for p in keep.parameters()}
    return [p for m in modules for p in m.parameters() if p.requires_grad and id(p) not in kept]


@contextmanager
def frozen(params: list[th.nn.Parameter]) -> Iterator[None]:
    """Temporarily stop autograd from computing the gradients of ``params``.

    The critics' parameter gradients from the actor loss would be discarded by their next
    ``zero_grad()`` anyway (as in SB3's SAC), so skipping them changes no number. ``params`` comes
    from :func:`trainable_params_except` (a features extractor shared with the actor stays trainable).
    """
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def lerp_(targets: list[th.Tensor], sources: list[th.Tensor], tau: float) -> None:
    """Polyak averaging ``target <- (1 - tau) target + tau source`` of many tensors in one call.

    Same update as SB3's ``polyak_update`` (up to float rounding: ``lerp`` computes
    ``target + tau (source - target)``), through PyTorch's multi-tensor ``lerp`` when available.
    """
    if len(targets) != len(sources):
        raise ValueError(f"{len(sources)} source tensors for {len(targets)} targets")
    with th.no_grad():
        if hasattr(th, "_foreach_lerp_"):
            th._foreach_lerp_(targets, sources, tau)
        else:  # pragma: no cover - older PyTorch
            for target, source in zip(targets, sources, strict=True):
                target.lerp_(source, tau)


def set_entropy_gradient(log_ent_coef: th.Tensor, log_prob: th.Tensor, target_entropy: float) -> th.Tensor:
    """Set the gradient of SAC's temperature loss ``-mean(log(alpha) (log pi + H_target))`` on ``log_ent_coef``.

    :returns: the loss value (detached), as SB3 logs it
    """
    grad = -(log_prob.detach() + target_entropy).mean()
    log_ent_coef.grad = grad.expand_as(log_ent_coef).clone()
    return (log_ent_coef.detach() * grad).mean()
