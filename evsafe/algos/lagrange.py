"""The Lagrange multiplier of the paper's eq. (20) and its dual update: a scalar, or the paper's network.

The paper (section IV) turns ``max_pi E[V_soft(s)]  s.t.  J_c(pi) < d`` (eq. (19)) into

    L(pi, lambda) = E_{s~D}[V_soft(s)] + lambda (d - J_c(pi))                         (20)

and alternates a primal step on ``pi`` with a dual step on ``lambda``. ``d L / d lambda = d - J_c``,
so the dual step *descends* ``L`` in ``lambda``, i.e. ``lambda`` grows while the constraint is
violated (``J_c > d``) and shrinks otherwise.

Two models of the multiplier (``lambda_model=`` of ``SACLagrangian``):

* ``"scalar"`` (:class:`LagrangeMultiplier`): one ``lambda >= 0``, kept by projection
  (``lambda <- clip(lambda, 0, lambda_max)`` after each step), not by a softplus parameterisation:
  projection lets ``lambda`` reach exactly 0 when the constraint is slack, so the primal objective
  becomes plain SAC again. Two update rules:

  - ``"gradient"``: one optimiser step (Adam by default, step size ``lr``) on
    ``loss = lambda * (d - J_c)`` followed by the projection (the OmniSafe ``Lagrange`` choice);
  - ``"pid"``: the PID-Lagrangian of Stooke, Achiam & Abbeel (ICML 2020), with error
    ``e = J_c - d``: ``I <- max(0, I + ki e)``, ``lambda = clip(kp e + I + kd max(0, J_c - J_c_prev),
    0, lambda_max)``. ``I`` starts at ``lambda_init``.
  - ``"relative"``: a plain (not Adam) gradient step on the relative violation,
    ``lambda <- clip(lambda + lr (J_c - d) / d, 0, lambda_max)``. The step is proportional to the
    violation, so it shrinks as ``J_c`` nears ``d`` (Adam's normalised step does not: with an
    estimate that lags the policy by episodes it settles into a limit cycle around ``lambda*``),
    and dividing by ``d`` makes ``lr`` independent of the cost's units. Needs ``d > 0``.

* ``"network"`` (:class:`LagrangeNetwork`): the paper's "Lagrange network" (section IV: two hidden
  layers, ReLU), a state-dependent multiplier ``lambda(s) = min(softplus(f_theta(s)), lambda_max) >= 0``
  trained by gradient steps on ``E_{s~D}[lambda(s) (d - J_c(s))]`` (the dual descent of eq. (20)
  with ``lambda`` inside the expectation); ``J_c(s)`` is chosen by ``SACLagrangian`` (see there).

Both are ``nn.Module`` objects (parameters + buffers) so that SB3's ``save()`` / ``load()`` store
them in the policy-independent ``.pth`` part of the zip archive.

The defaults of the dual variable are the module constants ``DEFAULT_*`` below; they are the single
source for :class:`LagrangeConfig` and for ``SACLagrangian``'s constructor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    create_mlp,
)
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn
from torch.nn import functional as F

LAMBDA_UPDATES = ("gradient", "pid", "relative")
LAMBDA_MODELS = ("scalar", "network")

# Defaults of the dual variable (dimensionless unless noted), used by LagrangeConfig and SACLagrangian.
DEFAULT_LAMBDA_INIT: float = 0.0
DEFAULT_LAMBDA_LR: float = 0.01
DEFAULT_LAMBDA_MAX: float | None = None
DEFAULT_LAMBDA_UPDATE: str = "gradient"
DEFAULT_PID_KP: float = 0.0
DEFAULT_PID_KI: float = 0.01
DEFAULT_PID_KD: float = 0.0
DEFAULT_LAMBDA_MODEL: str = "scalar"
#: ``lambda(s) = softplus(z) > 0`` never reaches 0: a ``"network"`` multiplier starts at
#: ``max(lambda_init, LAMBDA_NETWORK_FLOOR)`` everywhere, and its dual step does not push a state's
#: ``lambda(s)`` further down once it is at or below this floor (see :meth:`LagrangeNetwork.update`).
LAMBDA_NETWORK_FLOOR: float = 0.01


@dataclass(frozen=True)
class LagrangeConfig:
    """Validated settings of :class:`LagrangeMultiplier` / :class:`LagrangeNetwork` (dimensionless unless noted).

    :param lambda_init: initial multiplier, >= 0
    :param lambda_lr: step size of the ``"gradient"`` and ``"relative"`` rules (> 0; unused by ``"pid"``); for the network,
        the optimiser's learning rate on its weights
    :param lambda_max: upper bound of the projection (``None``: no upper bound)
    :param update: ``"gradient"``, ``"pid"`` or ``"relative"`` (the network supports ``"gradient"`` only)
    :param pid_kp, pid_ki, pid_kd: PID gains, each >= 0 (used by ``"pid"`` only)
    :param optimizer_class: optimiser of the ``"gradient"`` rule
    :param optimizer_kwargs: extra optimiser arguments (learning rate excluded)
    """

    lambda_init: float = DEFAULT_LAMBDA_INIT
    lambda_lr: float = DEFAULT_LAMBDA_LR
    lambda_max: float | None = DEFAULT_LAMBDA_MAX
    update: str = DEFAULT_LAMBDA_UPDATE
    pid_kp: float = DEFAULT_PID_KP
    pid_ki: float = DEFAULT_PID_KI
    pid_kd: float = DEFAULT_PID_KD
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
    """A scalar ``lambda >= 0`` with its dual update (``lambda_model="scalar"``).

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
        The returned loss ``lambda (d - J_c)`` uses ``lambda`` before the step.
        :raises ValueError: if the estimate is not finite.
        """
        if not math.isfinite(constraint_estimate):
            raise ValueError(f"constraint estimate J_c={constraint_estimate!r} is not finite")
        violation = constraint_estimate - cost_limit  # J_c - d
        if self.config.update == "relative":
            if not cost_limit > 0:
                raise ValueError(f'lambda_update="relative" divides by the cost limit d, which must be > 0, got {cost_limit!r}')
            lambda_loss = self.value * (-violation)  # lambda (d - J_c)   (20)
            with th.no_grad():  # lambda <- lambda + lr (J_c - d) / d, then the projection
                self.multiplier.add_(self.config.lambda_lr * violation / cost_limit)
            self._project()
            return lambda_loss
        if self.config.update == "gradient":
            assert self.optimizer is not None
            lambda_loss = self.value * (-violation)  # lambda (d - J_c), descended in lambda   (20)
            # d loss / d lambda = d - J_c, set directly: the same gradient as autograd, without its overhead
            if self.multiplier.grad is None:
                self.multiplier.grad = th.zeros_like(self.multiplier)
            self.multiplier.grad.fill_(-violation)
            self.optimizer.step()
            self._project()
            return lambda_loss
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


def _inverse_softplus(y: float) -> float:
    """``x`` with ``softplus(x) = log(1 + e^x) = y`` (``y > 0``)."""
    return y + math.log(-math.expm1(-y))


class LagrangeNetwork(nn.Module):
    """The paper's Lagrange network: ``lambda(s) = min(softplus(f_theta(s)), lambda_max) >= 0`` (``lambda_model="network"``).

    ``f_theta`` is an MLP on the flattened observation (SB3's ``FlattenExtractor``, or
    ``CombinedExtractor`` for ``Dict`` spaces, after SB3's ``preprocess_obs``) with ReLU hidden layers
    ``net_arch`` (the paper: two) and one linear output. Its output layer starts with zero weights
    and the bias ``softplus^-1(max(lambda_init, LAMBDA_NETWORK_FLOOR))``, so ``lambda(s)`` starts
    constant. The dual step is an optimiser step (``config.optimizer_class``, learning rate
    ``config.lambda_lr``) on ``E_s[lambda(s) (d - J_c(s))]``, projected like the scalar's: states
    with ``lambda(s) <= LAMBDA_NETWORK_FLOOR`` and a slack constraint (``J_c(s) < d``) contribute no
    gradient. Without that, Adam (which rescales the vanishing softplus gradient) keeps driving the
    pre-activation down through a long slack phase (e.g. while the cost critic is still near 0), and
    ``lambda(s)`` then needs thousands of steps to rise once the constraint binds.

    :param observation_space: observation space of the env (the network's input)
    :param config: validated settings (``update`` must be ``"gradient"``; the PID gains are unused)
    :param net_arch: hidden layer sizes, e.g. ``[256, 256]``
    :param normalize_images: passed to ``preprocess_obs`` (as in SB3 policies)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        config: LagrangeConfig,
        net_arch: list[int],
        normalize_images: bool = True,
    ):
        if config.update != "gradient":
            raise ValueError(f'lambda_model="network" is trained by gradient steps: lambda_update must be "gradient", got {config.update!r}')
        if not isinstance(net_arch, (list, tuple)) or not net_arch or not all(isinstance(n, int) and n > 0 for n in net_arch):
            raise ValueError(f"lambda_net_arch must be a non-empty list of positive ints, got {net_arch!r}")
        super().__init__()
        self.config = config
        self.observation_space = observation_space
        self.normalize_images = normalize_images
        self.net_arch = list(net_arch)
        self.features_extractor: BaseFeaturesExtractor = (
            CombinedExtractor(observation_space) if isinstance(observation_space, spaces.Dict) else FlattenExtractor(observation_space)
        )
        self.net = nn.Sequential(*create_mlp(self.features_extractor.features_dim, 1, self.net_arch, nn.ReLU))
        init = max(float(config.lambda_init), LAMBDA_NETWORK_FLOOR)
        output = self.net[-1]
        assert isinstance(output, nn.Linear)
        nn.init.zeros_(output.weight)
        nn.init.constant_(output.bias, _inverse_softplus(init))
        if config.lambda_max is not None:
            init = min(init, config.lambda_max)
        # Batch mean of lambda(s) at the last training step (saved with the module: ``value`` survives load()).
        self.register_buffer("recent_mean", th.tensor(init))
        self.optimizer: th.optim.Optimizer = config.optimizer_class(self.parameters(), lr=config.lambda_lr, **config.optimizer_kwargs)

    @property
    def value(self) -> float:
        """Batch mean of ``lambda(s)`` over the states of the most recent training step (initial value before)."""
        return float(self.recent_mean)

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        """``lambda(s)`` for a batch of observations, shape ``(B, 1)``, dimensionless, >= 0."""
        features = self.features_extractor(preprocess_obs(obs, self.observation_space, normalize_images=self.normalize_images))
        lam = F.softplus(self.net(features))
        if self.config.lambda_max is not None:
            lam = lam.clamp(max=self.config.lambda_max)
        return lam

    def record_mean(self, lam: th.Tensor) -> None:
        """Store the batch mean of ``lam`` (``(B, 1)``) as :attr:`value`."""
        with th.no_grad():
            self.recent_mean.copy_(lam.detach().mean())

    def update(self, lam: th.Tensor, violation: th.Tensor | float) -> float:
        """One dual step: descend ``E_s[lambda(s) (d - J_c(s))]`` in the network's weights; returns that loss.

        :param lam: ``lambda(s)`` from :meth:`forward` (with its graph), shape ``(B, 1)``
        :param violation: ``J_c(s) - d``, shape ``(B, 1)`` (per state) or a float (one estimate for all)
        :raises ValueError: if the violation is not finite.
        """
        if not isinstance(violation, th.Tensor) and not math.isfinite(violation):
            raise ValueError(f"constraint violation J_c - d={violation!r} is not finite")
        violation = th.as_tensor(violation, dtype=lam.dtype, device=lam.device).detach()
        if not bool(th.isfinite(violation).all()):
            raise ValueError("constraint violation J_c(s) - d is not finite")
        # projected step: no descent for states already at the floor whose constraint is slack
        active = ~((lam.detach() <= LAMBDA_NETWORK_FLOOR) & (violation < 0))
        lambda_loss = (lam * (-violation) * active).mean()  # E_s[lambda(s) (d - J_c(s))], descended in theta   (20)
        self.optimizer.zero_grad()
        lambda_loss.backward()
        self.optimizer.step()
        return float(lambda_loss.detach())
