"""Step 1 of the tuning study: rule out an env / observation bug before tuning RL.

A policy that reads ONLY the observation vector (``env.obs_slices["chargers"]``: per charger
``connected, E^r, T^r``) and charges every connected EV with ``E^r > 0`` at full power must
match the uncontrolled reference (which reads the env's schedule) on unfinished demand. The
script also checks that observation triple ``i`` belongs to action index ``i`` (the power of
charger ``i`` is non-zero only when triple ``i`` says "connected") and prints the reward scale
and the V2G arbitrage opportunities of the default scenarios.

    python experiments/tune_obs_check.py
"""

from __future__ import annotations

import numpy as np

from evsafe.baselines import uncontrolled
from evsafe.data import ScenarioSet
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.evaluation import evaluate


class ObsOnlyFullCharge:
    """Charges every charger whose observation triple says connected with ``E^r > 0``."""

    def __init__(self, env: EVChargingGridEnv):
        self.sl = env.obs_slices["chargers"]
        self.n_ch, self.n_st = env.n_chargers, env.n_stations

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        triples = obs[self.sl].reshape(self.n_ch, 3)
        charge = ((triples[:, 0] > 0.5) & (triples[:, 1] > 0.0)).astype(np.float64)
        return np.concatenate([charge, -np.ones(self.n_st)])


def index_alignment(env: EVChargingGridEnv, split: str = "test") -> tuple[int, int]:
    """Steps where a charger got power while its obs triple said 'not connected' (should be 0),
    and steps where an obs-connected EV with E^r > 0 got none (also 0 unless at E^max)."""
    bad_power, starved = 0, 0
    policy = ObsOnlyFullCharge(env)
    for day in range(len(env.scenarios.days(split))):
        obs, _ = env.reset(options={"split": split, "day": day})
        done = False
        while not done:
            trip = obs[env.obs_slices["chargers"]].reshape(env.n_chargers, 3)
            action = np.concatenate([np.ones(env.n_chargers), -np.ones(env.n_stations)])  # ask all
            obs2, _, done, _, info = env.step(action)
            p = info["charger_kw"]
            bad_power += int(np.sum((trip[:, 0] < 0.5) & (np.abs(p) > 1e-9)))
            starved += int(np.sum((trip[:, 0] > 0.5) & (trip[:, 1] > 0) & (p <= 1e-9)))
            obs = obs2
    del policy
    return bad_power, starved


def main() -> None:
    scenarios = ScenarioSet.default(seed=0)
    env = EVChargingGridEnv(scenarios=scenarios)
    for name, pol in (("obs_only_full_charge", ObsOnlyFullCharge(env)), ("uncontrolled", uncontrolled()),
                      ("idle", lambda o: np.concatenate([np.zeros(env.n_chargers), -np.ones(env.n_stations)]))):
        res = evaluate(pol, scenarios, env=EVChargingGridEnv(scenarios=scenarios))
        t = res.totals
        print(f"{name:22s} cost {t['cost_aud']:8.1f} AUD  UD {t['unfinished_kwh']:7.1f} kWh  VVN {t['vvn']:4.0f}  "
              f"VVA {t['vva_pu']:.4f}  energy {t['energy_cost_aud']:.1f}  degr {t['degradation_cost_aud']:.1f}")
    bad, starved = index_alignment(env)
    print(f"alignment: power on obs-disconnected charger {bad} charger-steps; obs-connected E^r>0 charger "
          f"with no power {starved} charger-steps")

    # reward scale and V2G incentives
    buy = np.concatenate([d.buy_aud_per_kwh for d in scenarios.days("train")])
    sell = np.concatenate([d.sell_aud_per_kwh for d in scenarios.days("train")])
    print(f"train days {len(scenarios.days('train'))}, test days {len(scenarios.days('test'))}")
    print(f"buy  AUD/kWh: min {buy.min():.3f} mean {buy.mean():.3f} max {buy.max():.3f}")
    print(f"sell AUD/kWh: min {sell.min():.3f} mean {sell.mean():.3f} p99 {np.quantile(sell, 0.99):.3f} "
          f"max {sell.max():.3f}; steps with sell > buy: {np.mean(sell > buy):.3%}; "
          f"sell > sigma ({env.config.sigma}): {np.mean(sell > env.config.sigma):.3%}")
    # per-step rewards under the idle and uncontrolled policies (reward scale for the critic)
    for name, pol in (("uncontrolled", uncontrolled()),):
        rewards = []
        pol_env = EVChargingGridEnv(scenarios=scenarios)
        for day in range(10):
            obs, _ = pol_env.reset(options={"split": "train", "day": day})
            pol.begin_day(pol_env)
            done = False
            while not done:
                obs, r, done, _, _ = pol_env.step(pol.act(obs))
                rewards.append(r)
        r = np.array(rewards)
        print(f"{name} per-step reward AUD: mean {r.mean():.3f} min {r.min():.3f} max {r.max():.3f}, "
              f"episode mean {r.sum() / 10:.1f}")
    sch_e = [s for s in scenarios.days("test")]
    n_ev = sum(len(d.sessions.arrival_step) for d in sch_e)
    print(f"test EV sessions: {n_ev}")


if __name__ == "__main__":
    main()
