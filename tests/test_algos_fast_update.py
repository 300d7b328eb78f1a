"""SACLagrangian's speed-only mechanics (evsafe.algos.fast_update) change no update: the fast and the
plain path give the same weights after the same gradient steps (to float rounding)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from evsafe.algos import SACLagrangian, TradeoffCMDP
from evsafe.algos.fast_update import fused_adam_available

th.set_num_threads(1)


def _trained(fast_update: bool) -> SACLagrangian:
    model = SACLagrangian("MlpPolicy", TradeoffCMDP(10), cost_limit=10.0, ent_coef="auto", learning_starts=50,
                          batch_size=32, policy_kwargs=dict(net_arch=[16, 16]), seed=0, device="cpu",
                          fast_update=fast_update)
    return model.learn(300)  # 250 gradient steps: critics, actor, temperature, targets and lambda


def test_fast_and_plain_paths_give_the_same_weights():
    fast, plain = _trained(True), _trained(False)
    fast_params, plain_params = fast.get_parameters(), plain.get_parameters()
    assert fast_params.keys() == plain_params.keys()
    compared = 0
    for name, state in fast_params["policy"].items():
        np.testing.assert_allclose(state.numpy(), plain_params["policy"][name].numpy(), rtol=1e-4, atol=1e-5, err_msg=name)
        compared += 1
    assert compared > 10  # actor, both critics, both cost critics and their targets
    assert fast.lagrange_multiplier == pytest.approx(plain.lagrange_multiplier, abs=1e-5)
    assert float(fast.log_ent_coef.detach()) == pytest.approx(float(plain.log_ent_coef.detach()), abs=1e-5)
    # the plain path really is plain: no fused optimiser (the fast one fuses where PyTorch can)
    assert not any(g.get("fused") for g in plain.actor.optimizer.param_groups)
    assert any(g.get("fused") for g in fast.actor.optimizer.param_groups) == fused_adam_available("cpu")


def test_fast_update_must_be_a_bool():
    with pytest.raises(ValueError, match="fast_update must be true or false"):
        SACLagrangian("MlpPolicy", TradeoffCMDP(10), cost_limit=1.0, fast_update="yes")
