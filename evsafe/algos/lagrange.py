"""The Lagrange multiplier of the paper's eq. (20) and its dual update.

The paper (section IV) turns ``max_pi E[V_soft(s)]  s.t.  J_c(pi) < d`` (eq. (19)) into

    L(pi, lambda) = E_{s~D}[V_soft(s)] + lambda (d - J_c(pi))                         (20)

and alternates a primal step on ``pi`` with a dual step on ``lambda``. ``d L / d lambda = d - J_c``,
so the dual step *descends* ``L`` in ``lambda``, i.e. ``lambda`` grows while the constraint is
violated (``J_c > d``) and shrinks otherwise. ``lambda >= 0`` is kept by projection
(``lambda <- clip(lambda, 0, lambda_max)`` after each step), not by a softplus parameterisation:
projection lets ``lambda`` reach exactly 0 when the constraint is slack, so the primal objective
becomes plain SAC again.

Two update rules are provided:

* ``"gradient"``: one optimiser step (Adam by default, step size ``lr``) on
  ``loss = lambda * (d - J_c)`` followed by the projection (the OmniSafe ``Lagrange`` choice).
* ``"pid"``: the PID-Lagrangian of Stooke, Achiam & Abbeel (ICML 2020), with error
  ``e = J_c - d``: ``I <- max(0, I + ki e)``, ``lambda = clip(kp e + I + kd max(0, J_c - J_c_prev),
  0, lambda_max)``. ``I`` starts at ``lambda_init``.

The multiplier and the PID state are an ``nn.Module`` (parameter + buffers) so that SB3's
``save()`` / ``load()`` store them in the policy-independent ``.pth`` part of the zip archive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import torch as th
from torch import nn

LAMBDA_UPDATES = ("gradient", "pid")


@dataclass(frozen=True)
class LagrangeConfig:
    """Validated settings of :class:`LagrangeMultiplier` (dimensionless unless noted).

    :param lambda_init: initial multiplier, >= 0
    :param lambda_lr: step size of the ``"gradient"`` rule (> 0; unused by ``"pid"``)
    :param lambda_max: upper bound of the projection (``None``: no upper bound)
    :param update: ``"gradient"`` or ``"pid"``
    :param pid_kp, pid_ki, pid_kd: PID gains, each >= 0 (used by ``"pid"`` only)
    :param optimizer_class: optimiser of the ``"gradient"`` rule
    :param optimizer_kwargs: extra optimiser arguments (learning rate excluded)
    """

    lambda_init: float = 0.0
    lambda_lr: float = 0.01
    lambda_max: float | None = None
    update: str = "gradient"
    pid_kp: float = 0.0
    pid_ki: float = 0.01
    pid_kd: float = 0.0
    optimizer_class: type[th.optim.Optimizer] = th.optim.Adam
    optimizer_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        def finite_nonneg(name: str, value: Any) -> None:
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")

        finite_nonneg("lambda_init", self.lambda_init)
        for name in ("pid_kp", "pid_ki", "pid_kd"):
            finite_nonneg(name, getattr(self, name))
        if not isinstance(self.lambda_lr, (int, float)) or not math.isfinite(self.lambda_lr) or self.lambda_lr <= 0:
            raise ValueError(f"lambda_lr must be a finite number > 0, got {self.lambda_lr!r}")
        if self.lambda_max is not None:
            finite_nonneg("lambda_max", self.lambda_max)
            if self.lambda_max < self.lambda_init:
                raise ValueError(f"lambda_max={self.lambda_max!r} is below lambda_init={self.lambda_init!r}")
        if self.update not in LAMBDA_UPDATES:
            raise ValueError(f"lambda_update must be one of {LAMBDA_UPDATES}, got {self.update!r}")


class LagrangeMultiplier(nn.Module):
    """A scalar ``lambda >= 0`` with its dual update.

    :param config: validated settings
    """

    def __init__(self, config: LagrangeConfig):
        super().__init__()
        self.config = config
        self.multiplier = nn.Parameter(th.tensor(float(config.lambda_init)), requires_grad=config.update == "gradient")
        # PID state (kept for both rules so that the state dict layout does not depend on the rule).
        self.register_buffer("pid_integral", th.tensor(float(config.lambda_init)))
        self.register_buffer("previous_estimate", th.tensor(float("nan")))
        self.optimizer: th.optim.Optimizer | None = None
        if config.update == "gradient":
            self.optimizer = config.optimizer_class([self.multiplier], lr=config.lambda_lr, **config.optimizer_kwargs)

    @property
    def value(self) -> float:
        """Current multiplier as a float."""
        return float(self.multiplier.detach())

    def detached(self) -> th.Tensor:
        """Current multiplier as a 0-d tensor outside the autograd graph (for the actor loss)."""
        return self.multiplier.detach()

    def _project(self) -> None:
        upper = self.config.lambda_max if self.config.lambda_max is not None else math.inf
        with th.no_grad():
            self.multiplier.clamp_(0.0, upper)

    def update(self, constraint_estimate: float, cost_limit: float) -> float:
        """One dual step of eq. (20) given ``J_c`` (estimate) and ``d``; returns the dual loss.

        Both arguments are in the same cost units (see ``SACLagrangian`` for the two scales).
        :raises ValueError: if the estimate is not finite.
        """
        if not math.isfinite(constraint_estimate):
            raise ValueError(f"constraint estimate J_c={constraint_estimate!r} is not finite")
        violation = constraint_estimate - cost_limit  # J_c - d
        if self.config.update == "gradient":
            assert self.optimizer is not None
            lambda_loss = self.multiplier * (-violation)  # lambda (d - J_c), descended in lambda   (20)
            self.optimizer.zero_grad()
            lambda_loss.backward()
            self.optimizer.step()
            self._project()
            return float(lambda_loss.detach())
        # PID-Lagrangian: proportional + integral (anti-windup at 0) + derivative on J_c increases.
        cfg = self.config
        previous = float(self.previous_estimate)
        rise = 0.0 if math.isnan(previous) else max(0.0, constraint_estimate - previous)
        integral = max(0.0, float(self.pid_integral) + cfg.pid_ki * violation)
        with th.no_grad():
            self.pid_integral.fill_(integral)
            self.previous_estimate.fill_(constraint_estimate)
            self.multiplier.fill_(cfg.pid_kp * violation + integral + cfg.pid_kd * rise)
        self._project()
        return float(self.multiplier.detach()) * (-violation)
