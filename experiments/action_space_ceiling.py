"""What a controller that does not see the future can reach on a preset's validation days, and
where the oracle's saving comes from (a diagnostic for docs/tuning.md; never the test days).

    python experiments/action_space_ceiling.py --preset stressed_spot [--config FILE]

Rows, each scored under exact AC on the validation days carved from the train split
(``data.validation_days`` of ``--config``, an evsafe experiment YAML, default the built-in
``ExperimentConfig()``: 12 days, the same as ``experiments/ablate.py``'s):

* price rules in the learners' action space (the built-in formulation: ``deadline_g2v``, one
  action per station): every station plays ``+1`` (fastest charging to the target) while the
  buy price now is at most the mean buy price known ahead (``Scenario.buy_ahead_aud_per_kwh``:
  a spot tariff's forecast) over the next ``k`` steps, else ``lo`` (``-1``: the least charging
  that meets the deadline; ``0``: halfway). One row reads the true future price instead (it
  sees the future: a reference, not a controller);
* ``oracle(voltage_limits=False)`` and the MPC (``evsafe.baselines.mpc``, train-day mean
  forecasts, AC-corrected limits), each as is and with no storage above the target: every
  EV's ``E^max`` capped at ``max(E^target, E^arrival)``, so no EV can take energy above what it
  leaves with and give it back later (what ``deadline_g2v`` and ``deadline`` cannot express
  either);
* the storage action mode ``deadline_store`` with one action per charger: constant actions,
  and the AC-safe oracle's schedule tracked in it (:class:`TrackedByBisection`), what that
  action space can express.

Prints one line per row: cost AUD, unfinished kWh, AC VVN, wall seconds. Same data, same
numbers (the LPs are deterministic; the rules have no randomness).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from typing import Any

import numpy as np


class Constant:
    """The same action ``value`` on every action entry, every step."""

    def __init__(self, value: float) -> None:
        self.value = value

    def begin_day(self, env: Any) -> None:
        self.shape = env.action_space.shape

    def act(self, obs: Any) -> np.ndarray:
        return np.full(self.shape, self.value, dtype=np.float32)


class PriceRule:
    """Station action ``+1`` while the buy price now is at most the mean known-ahead buy price
    of the next ``k`` steps, else ``lo``; ``truth=True`` reads the true future price instead."""

    def __init__(self, k: int, lo: float = -1.0, truth: bool = False) -> None:
        self.k, self.lo, self.truth = k, lo, truth

    def begin_day(self, env: Any) -> None:
        self.env = env

    def act(self, obs: Any) -> np.ndarray:
        env, t = self.env, self.env.t
        ahead = env.scenario.buy_aud_per_kwh if self.truth else env.scenario.buy_ahead_aud_per_kwh
        future = ahead[t + 1:min(env.n_steps, t + 1 + self.k)]
        now = env.scenario.buy_aud_per_kwh[t]
        a = 1.0 if future.size == 0 or now <= future.mean() else self.lo
        return np.full(env.action_space.shape, a, dtype=np.float32)


class TrackedByBisection:
    """The action, one per charger, whose mapped power is nearest to a plan's (day name -> kW,
    ``(T, n_chargers)``), by bisection on each charger's action (every deadline mapping is
    non-decreasing in it); for ``action_granularity: charger``."""

    def __init__(self, plans: dict[str, np.ndarray], iterations: int = 40) -> None:
        self.plans, self.iterations = plans, iterations

    def begin_day(self, env: Any) -> None:
        if env.config.action_granularity != "charger" or env.n_trade_actions:
            raise ValueError("TrackedByBisection needs one action per charger and greedy trading")
        self.env, self.plan = env, self.plans[env.scenario.name]

    def act(self, obs: Any) -> np.ndarray:
        want = self.plan[self.env.t]
        lo, hi = -np.ones(self.env.n_chargers), np.ones(self.env.n_chargers)
        for _ in range(self.iterations):
            mid = 0.5 * (lo + hi)
            below = self.env.charger_request(mid).p_kw < want
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        return (0.5 * (lo + hi)).astype(np.float32)


def without_storage(scenarios: Any) -> Any:
    """``scenarios`` with every test-split EV's ``E^max`` capped at ``max(E^target, E^arrival)``
    (kWh): no energy above the target can be stored for a later discharge."""
    days = []
    for day in scenarios.test:
        s = day.sessions
        cap = np.minimum(s.e_max_kwh, np.maximum(s.e_target_kwh, s.e_arrival_kwh))
        days.append(dataclasses.replace(day, sessions=dataclasses.replace(s, e_max_kwh=cap)))
    return dataclasses.replace(scenarios, test=tuple(days))


def main(argv: list[str] | None = None) -> int:
    from evsafe import evaluate
    from evsafe.evaluation import baseline_policy
    from evsafe.training.builders import build_scenarios, reference_env_config
    from evsafe.training.config import ExperimentConfig, load_config, with_overrides

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default=None,
                   help="evsafe experiment YAML, the base settings (default: the built-in ExperimentConfig())")
    p.add_argument("--preset", default=None, help="scenario preset (default: the base config's data.preset)")
    p.add_argument("--sections", default="rules,storage,store_mode",
                   help="which rows: rules (price rules), storage (floor and MPC with and without storage), "
                        "store_mode (deadline_store per charger)")
    args = p.parse_args(argv)
    sections = set(args.sections.split(","))
    if not sections <= {"rules", "storage", "store_mode"}:
        raise SystemExit(f"--sections: unknown {sorted(sections - {'rules', 'storage', 'store_mode'})}")
    base = ExperimentConfig() if args.config is None else load_config(args.config)
    config = with_overrides(base, preset=args.preset, source="action_space_ceiling")
    scenarios = build_scenarios(config)
    learner_env = config.env.replace(preset=config.data.preset)
    paper_env = reference_env_config(config)

    def show(name: str, policy: Any, scen: Any, env_config: Any) -> None:
        t0 = time.time()
        tot = evaluate(policy, scen, config=env_config).totals
        print(f"{name:<62} cost {float(tot['cost_aud']):8.1f} AUD  UD {float(tot['unfinished_kwh']):6.1f} kWh  "
              f"VVN {int(tot['vvn']):4d}  ({time.time() - t0:.0f} s)", flush=True)

    print(f"preset {config.data.preset!r}, {len(scenarios.test)} validation days, AC judge")
    if "rules" in sections:
        show("constant +1 (learners' action space)", PriceRule(0), scenarios, learner_env)
        for k, lo in ((8, -1.0), (16, -1.0), (32, -1.0), (96, -1.0), (32, 0.0)):
            show(f"price rule, forecast, next {k} steps, else {lo:+g}", PriceRule(k, lo), scenarios, learner_env)
        show("price rule, TRUE future price, next 16 steps, else -1", PriceRule(16, truth=True), scenarios, learner_env)
    if "storage" in sections:
        capped = without_storage(scenarios)
        for name in ("oracle_unconstrained", "mpc"):
            show(f"{name}", baseline_policy(name), scenarios, paper_env)
            show(f"{name}, no storage above the target", baseline_policy(name), capped, paper_env)
    if "store_mode" not in sections:
        return 0
    # the storage action mode, one action per charger: constants, and the AC-safe oracle tracked in it
    store_env = learner_env.replace(action_mode="deadline_store", action_granularity="charger")
    for c in (-0.5, 0.0, 0.25):
        show(f"deadline_store per charger, constant {c:+g}", Constant(c), scenarios, store_env)
    oracle = baseline_policy("oracle")
    show("oracle (AC-safe)", oracle, scenarios, paper_env)
    plans = {day.name: s.p_kw for day, s in zip(scenarios.days("test"), oracle.schedules, strict=True)}
    show("the AC-safe oracle tracked in deadline_store per charger", TrackedByBisection(plans), scenarios, store_env)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
