"""``MPCTuning``: the learner tunes the MPC instead of correcting its powers (``train.base_route:
mpc_tuning``).

Each step the agent's action ``a`` in ``[-1, 1]^2`` sets two parameters of an
:class:`~evsafe.baselines.mpc.MPCPolicy` that then plans and acts on the wrapped env (live, from the
real state):

* ``a_0``: the **voltage margin** of the MPC's AC-corrected limits, ``margin_pu = max_margin_pu x
  max(a_0, 0)`` p.u. (``a_0 <= 0``: the built-in margin, 0): the learned constraint tightening;
* ``a_1``: a **correction of the buy-price forecast** of the later steps of the receding day,
  ``+ max_price_bias_aud_per_kwh x a_1`` AUD/kWh on every later step (the current step's price is
  observed and stays): the MPC then believes later energy dearer (``a_1 > 0``: charge now) or
  cheaper (``a_1 < 0``: wait).

At ``a = 0`` both are the MPC's own (margin 0, no correction, the forecast object returned
unchanged), so a policy whose actions are zero is the MPC, to the bit. Every action the MPC
takes is its LP's plan, so the deadline and battery limits hold as they do for the MPC.

Observation: the wrapped env's (unchanged); ``info`` gains ``mpc_margin_pu`` and
``mpc_buy_bias_aud_per_kwh``, and ``tuning_action_clipped`` (how far the action lay outside
``[-1, 1]``, summed; it is clipped).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from evsafe.baselines.mpc import Forecast, Forecaster, MPCPolicy, TrainMeanForecaster, mpc

#: Built-in range of the learner's margin, p.u., and of its buy-price correction, AUD/kWh.
MAX_MARGIN_PU = 0.01
MAX_PRICE_BIAS_AUD_PER_KWH = 0.05


class BuyPriceBias:
    """A :class:`~evsafe.baselines.mpc.Forecaster` that adds ``bias_aud_per_kwh`` to another one's
    buy price of every step (the buy price known in advance where that one gives none). At a
    bias of 0 it returns the other forecaster's :class:`Forecast` itself."""

    def __init__(self, base: Forecaster | None = None) -> None:
        self.base: Forecaster = TrainMeanForecaster() if base is None else base
        self.bias_aud_per_kwh = 0.0

    def __call__(self, env: Any, start: int, n: int) -> Forecast:
        forecast = self.base(env, start, n)
        if self.bias_aud_per_kwh == 0.0:
            return forecast
        buy = forecast.buy_aud_per_kwh
        if buy is None:  # the buy price known in advance (the TOU tariff, or a spot tariff's forecast)
            buy = env.scenario.buy_ahead_aud_per_kwh[start:start + n]
        return forecast._replace(buy_aud_per_kwh=np.asarray(buy, dtype=float) + self.bias_aud_per_kwh)


class MPCTuning(gym.Wrapper):
    """The agent sets the MPC's voltage margin and buy-price correction each step; the MPC acts.

    :param env: an :class:`~evsafe.envs.EVChargingGridEnv` (possibly wrapped) in the paper's power
        actions (``action_mode="power"``, ``action_granularity="charger"``, ``trading="agent"``)
    :param policy: the MPC (default ``mpc()``); its forecaster is wrapped in :class:`BuyPriceBias`
    :param max_margin_pu: the margin at ``a_0 = 1``, p.u., in ``(0, 0.05)``
    :param max_price_bias_aud_per_kwh: the buy-price correction at ``a_1 = +-1``, AUD/kWh, > 0
    :raises ValueError: for bad ranges, at ``step()`` for an action of the wrong shape or not finite
    """

    def __init__(self, env: gym.Env, policy: MPCPolicy | None = None, max_margin_pu: float = MAX_MARGIN_PU,
                 max_price_bias_aud_per_kwh: float = MAX_PRICE_BIAS_AUD_PER_KWH) -> None:
        super().__init__(env)
        if not 0.0 < float(max_margin_pu) < 0.05:
            raise ValueError(f"MPCTuning: max_margin_pu must be in (0, 0.05) p.u., got {max_margin_pu!r}")
        if not 0.0 < float(max_price_bias_aud_per_kwh) < np.inf:
            raise ValueError(f"MPCTuning: max_price_bias_aud_per_kwh must be a finite number > 0 AUD/kWh, "
                             f"got {max_price_bias_aud_per_kwh!r}")
        self.policy = mpc() if policy is None else policy
        self.base_margin_pu = float(self.policy.margin_pu)
        self.forecast = BuyPriceBias(self.policy.forecaster)
        self.policy.forecaster = self.forecast
        self.max_margin_pu = float(max_margin_pu)
        self.max_price_bias_aud_per_kwh = float(max_price_bias_aud_per_kwh)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._obs: np.ndarray | None = None

    def parameters(self, action: np.ndarray) -> tuple[float, float]:
        """``(margin_pu, buy_bias_aud_per_kwh)`` of an action in ``[-1, 1]^2``."""
        return (self.base_margin_pu + self.max_margin_pu * max(float(action[0]), 0.0),
                self.max_price_bias_aud_per_kwh * float(action[1]))

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self.policy.begin_day(self.env.unwrapped)
        self._obs = obs
        return obs, info

    def step(self, action: np.ndarray):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"MPCTuning: the action must be 2 finite numbers (margin, buy-price correction), "
                             f"got {np.asarray(action)!r}")
        clipped = np.clip(a, -1.0, 1.0)
        margin, bias = self.parameters(clipped)
        self.policy.margin_pu = margin
        self.forecast.bias_aud_per_kwh = bias
        obs, reward, terminated, truncated, info = self.env.step(self.policy.act(self._obs))
        self._obs = obs
        info = dict(info, mpc_margin_pu=margin, mpc_buy_bias_aud_per_kwh=bias,
                    tuning_action_clipped=float(np.abs(a - clipped).sum()))
        return obs, reward, terminated, truncated, info
