"""Every policy on every named network (issue 14): one run of each reference policy and each
learner on each of case33bw, mv_oberrhein, 1-MV-rural--0-sw and 1-MV-semiurb--0-sw with the same
20-station rule, and the oracle's solve time per day there.

    python experiments/policies_on_networks.py [--days 2] [--episodes 4] [--networks NAME ...] [--config FILE]
        [--out docs/results/policies_on_networks]

Per network: ``stations: {n_stations: 20, chargers_per_station: 5, placement: weakest}`` (100
chargers), the network's default base load, the embedded default scenarios (``data.n_days: 20``:
15 train days, 5 test days), judged under exact AC on the first ``--days`` test days (totals over
them). Reference policies: uncontrolled, rule_based, mpc, the AC-safe oracle (its wall time per
day, the LP solves it iterated, and one LinDistFlow LP solve of the same day timed on its own).
Learners: SACL, SAC and DDPG built by the training stack (``n_envs`` 2, the batched env, AC) and
trained for ``--episodes`` days only (``learning_starts`` 96, batch 64): this shows that each runs
end to end there, not what it learns (Table I on semiurb, ``experiments/table1_semiurb.py``, trains
for 200 days). Writes ``runs.csv``; prints the table in markdown.

``--config`` (an evsafe experiment YAML; default: the built-in ``ExperimentConfig()``) is the base
of every run; the script sets the network, the station rule, the ``stressed`` preset, no
validation days and ``data.n_days: min(20, the base's)`` (the embedded default's 75 when unset),
so a small config stays small.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

NETWORKS = ("case33bw", "mv_oberrhein", "1-MV-rural--0-sw", "1-MV-semiurb--0-sw")
RULE = {"n_stations": 20, "chargers_per_station": 5, "placement": "weakest"}
#: Days of the embedded default per network (15 train, 5 test), or the base config's when fewer.
N_DAYS = 20


def _config(base, network: str, algo: str, episodes: int):
    from evsafe.data import DEFAULT_N_DAYS
    from evsafe.training.config import with_overrides

    # preset "stressed": the TOU buy tariff these runs were measured under (the station layout is RULE)
    return with_overrides(base, algo=algo, seed=0, episodes=episodes,
                          env={"network": network, "stations": RULE},
                          data={"n_days": min(N_DAYS, base.data.n_days or DEFAULT_N_DAYS), "validation_days": 0,
                                "preset": "stressed"},
                          train={"n_envs": 2, "eval_every_episodes": 0, "select_model": "final"},
                          algo_params={algo: {"learning_starts": 96, "batch_size": 64}})


def _row(network: str, policy: str, result, wall_s: float, n_bus: int, **extra) -> dict:
    tot = result.totals
    return {"network": network, "n_bus": n_bus, "policy": policy, "cost_aud": tot["cost_aud"], "vvn_ac": tot["vvn"],
            "unfinished_kwh": tot["unfinished_kwh"], "wall_s": wall_s, **extra}


def run_network(base, network: str, n_days: int, episodes: int) -> list[dict]:
    """The rows of ``network``: the reference policies and the learners on the first ``n_days``
    test days, every run built on the experiment config ``base``."""
    from evsafe import evaluate
    from evsafe.baselines import oracle
    from evsafe.baselines.oracle_lp import oracle_problem_from_env, solve_oracle_day
    from evsafe.envs.ev_charging_grid import EVChargingGridEnv
    from evsafe.evaluation import baseline_policy
    from evsafe.training.builders import build_scenarios, env_config, reference_env_config
    from evsafe.training.run import build_model, make_training_env

    config = _config(base, network, "sacl", episodes)
    scenarios = build_scenarios(config)
    ref_config = reference_env_config(config)
    days = list(range(min(n_days, len(scenarios.test))))
    probe = EVChargingGridEnv(config=ref_config, scenarios=scenarios)
    n_bus = probe.n_bus
    rows = []
    for name in ("uncontrolled", "rule_based", "mpc"):
        start = time.perf_counter()
        result = evaluate(baseline_policy(name), scenarios, config=ref_config, days=days)
        rows.append(_row(network, name, result, time.perf_counter() - start, n_bus))
        print(rows[-1], flush=True)
    lp_s = []
    for d in days:  # one LinDistFlow LP of each day, timed alone
        probe.reset(options={"split": "test", "day": d})
        problem = oracle_problem_from_env(probe)
        start = time.perf_counter()
        solve_oracle_day(probe.scenario, problem)
        lp_s.append(time.perf_counter() - start)
    policy = oracle()
    start = time.perf_counter()
    result = evaluate(policy, scenarios, config=ref_config, days=days)
    wall = time.perf_counter() - start
    rows.append(_row(network, "oracle", result, wall, n_bus, lp_solve_s_per_day=float(np.mean(lp_s)),
                     oracle_s_per_day=wall / len(days),
                     lp_solves_per_day=float(np.mean([p.iterations for p in policy.schedules]))))
    print(rows[-1], flush=True)
    for algo in ("sacl", "sac", "ddpg"):
        config = _config(base, network, algo, episodes)
        start = time.perf_counter()
        env = make_training_env(config, scenarios)
        model = build_model(config, env, None, scenarios=scenarios)
        model.learn(episodes * probe.n_steps)
        train_s = time.perf_counter() - start
        start = time.perf_counter()
        result = evaluate(model, scenarios, config=env_config(config), days=days)  # as trained
        rows.append(_row(network, algo, result, time.perf_counter() - start + train_s, n_bus, train_s=train_s))
        print(rows[-1], flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--days", type=int, default=2, help="test days per network (from the first)")
    parser.add_argument("--episodes", type=int, default=4, help="training days per learner")
    parser.add_argument("--networks", nargs="+", default=list(NETWORKS), help="named networks (default: all four)")
    parser.add_argument("--config", type=Path, default=None,
                        help="evsafe experiment YAML, the base settings (default: the built-in ExperimentConfig())")
    parser.add_argument("--out", type=Path, default=Path("docs/results/policies_on_networks"),
                        help="folder for runs.csv")
    args = parser.parse_args(argv)
    import torch

    from evsafe.training.config import ExperimentConfig, load_config

    torch.set_num_threads(1)
    base = ExperimentConfig() if args.config is None else load_config(args.config)
    rows = [row for network in args.networks for row in run_network(base, network, args.days, args.episodes)]
    frame = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(args.out / "runs.csv", index=False, float_format="%.4f")
    print(frame.to_string(index=False, float_format=lambda x: f"{x:,.2f}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
