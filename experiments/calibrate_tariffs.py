"""The price of safety under other buy tariffs (the fourth calibration target, docs/calibration.md).

On the ``stressed`` preset the perfect-foresight plan respects the voltage limits almost for free
under its TOU tariff (0.008 % on the test days): the cheap windows are hours long, and inside a
window the LP can spread charging over the steps at no cost. This script measures, on a few
**train** days of ``ScenarioSet.default(seed=0, preset="stressed")``, how that changes with the buy
tariff, every other input the preset's (stations, sessions, PV, base load, wholesale sell price):

* ``tou``: the preset's TOU tariff (``evsafe.data.tariffs.TOUTariff()``);
* ``solar_soak``: the same rates with a midday off-peak window 11:00-15:00 and the evening peak
  extended to 21:00;
* ``fixed_wholesale_shape``: a fixed (every day the same, published in advance) tariff that follows
  the mean wholesale price of the train days per time of day, plus a network-and-retail adder;
* ``wholesale_pass_through``: each day's own wholesale price plus the adder (a dynamic retail
  plan; with the default adder it is the buy price of the ``stressed_spot`` preset, whose days
  also carry the train-mean forecast that observations and the MPC read; the oracles here know
  the day, so the forecast does not enter);
* ``wholesale_pass_through_floored``: the same with the wholesale part floored at 0 AUD/kWh (a
  plan that never pays its customers to consume: no negative buy price, so the LP has no reason
  to burn energy in simultaneous charging and discharging).

For each it solves the AC-safe oracle and ``oracle(voltage_limits=False)`` per day and prints
their costs, the price of safety (AC-safe / floor - 1) and the floor's AC violations. Runtime:
about 75 s per tariff for 4 days on a free core (measured 72-78 s; the AC-safe oracle dominates; 16-54 s on 2026-12-15). Each row also gives uncontrolled charging's AC violations per day.

Usage::

    python experiments/calibrate_tariffs.py [--days 0 5 10 20] [--adder 0.12] [--tariffs NAME ...]
                                            [--residential-chargers N] [--workplace-chargers N]
                                            [--config FILE] [--out results/calibration]

``--config`` (an evsafe experiment YAML; default: the built-in ``ExperimentConfig()``) gives the
env settings the policies are judged in (``reference_env_config``); the days are always the
``stressed`` preset's embedded default. ``--days 0 --tariffs tou --residential-chargers 1
--workplace-chargers 1`` is a smoke run.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import pandas as pd

from evsafe.baselines import oracle, uncontrolled
from evsafe.data import ScenarioSet
from evsafe.data.presets import get_preset
from evsafe.data.tariffs import SpotPassThroughTariff, TOUTariff, trade_aud_per_kwh
from evsafe.evaluation import evaluate
from evsafe.training.builders import reference_env_config
from evsafe.training.config import ExperimentConfig, load_config

#: TOU rates with a midday off-peak ("solar soak") window, AUD/kWh as TOUTariff's.
SOLAR_SOAK = TOUTariff(peak_windows_h=((7.0, 9.0), (17.0, 21.0)),
                       shoulder_windows_h=((9.0, 11.0), (15.0, 17.0), (21.0, 22.0)))


def with_buy(scenarios: ScenarioSet, buy_of) -> ScenarioSet:
    """``scenarios`` with each day's buy price replaced by ``buy_of(day)`` (AUD/kWh per step) and
    the trade price recomputed as the midpoint, as the embedded default does."""
    def one(s):
        buy = np.asarray(buy_of(s), dtype=np.float64)
        return dataclasses.replace(s, buy_aud_per_kwh=buy, trade_aud_per_kwh=trade_aud_per_kwh(buy, s.sell_aud_per_kwh))
    return ScenarioSet(tuple(one(s) for s in scenarios.train), tuple(one(s) for s in scenarios.test),
                       scenarios.stations, scenarios.dt_h, scenarios.source + " (buy tariff replaced)")


def tariffs(base: ScenarioSet, adder: float) -> dict[str, ScenarioSet]:
    dt_h = base.dt_h
    mean_sell = np.mean([s.sell_aud_per_kwh for s in base.train], axis=0)
    spot = SpotPassThroughTariff(adder_aud_per_kwh=adder)  # stressed_spot's tariff at the default adder
    return {
        "tou": base,
        "solar_soak": with_buy(base, lambda s: SOLAR_SOAK.buy_aud_per_kwh(dt_h)),
        "fixed_wholesale_shape": with_buy(base, lambda s: mean_sell + adder),
        "wholesale_pass_through": with_buy(base, lambda s: spot.day_buy_aud_per_kwh(dt_h, s.sell_aud_per_kwh)),
        "wholesale_pass_through_floored": with_buy(base, lambda s: np.maximum(s.sell_aud_per_kwh, 0.0) + adder),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--days", type=int, nargs="+", default=[0, 5, 10, 20],
                        help="train-day positions (default: 0 5 10 20)")
    parser.add_argument("--adder", type=float, default=0.12,
                        help="network and retail charge added to the wholesale price, AUD/kWh (an assumption)")
    parser.add_argument("--out", type=Path, default=None, help="write price_of_safety_tariffs.csv here")
    parser.add_argument("--tariffs", nargs="+", default=None, help="only these tariffs (default: all)")
    parser.add_argument("--residential-chargers", type=int, default=None,
                        help="chargers per residential station (default: the preset's 40)")
    parser.add_argument("--workplace-chargers", type=int, default=None,
                        help="chargers per workplace station (default: the preset's 40)")
    parser.add_argument("--config", type=Path, default=None,
                        help="evsafe experiment YAML of the env settings (default: the built-in ExperimentConfig())")
    args = parser.parse_args(argv)
    config = ExperimentConfig() if args.config is None else load_config(args.config)
    stations = get_preset("stressed").stations
    for profile, n in (("residential", args.residential_chargers), ("workplace", args.workplace_chargers)):
        if n is None:
            continue
        if n < 1:
            raise ValueError(f"--{profile}-chargers must be >= 1, got {n}")
        stations = tuple(dataclasses.replace(st, n_chargers=n) if st.session_profile == profile else st
                         for st in stations)
    base = ScenarioSet.default(seed=0, preset="stressed", stations=stations)
    from evsafe.envs.ev_charging_grid import EVChargingGridEnv

    rows = []
    for name, scenarios in tariffs(base, args.adder).items():
        if args.tariffs is not None and name not in args.tariffs:
            continue
        env = EVChargingGridEnv(config=reference_env_config(config, stations=stations), scenarios=scenarios)
        start = time.perf_counter()
        floor = evaluate(oracle(voltage_limits=False), env=env, split="train", days=args.days).totals
        safe = evaluate(oracle(), env=env, split="train", days=args.days).totals
        wall_s = time.perf_counter() - start
        unc = evaluate(uncontrolled(), env=env, split="train", days=args.days).totals
        row = {"tariff": name, "days": len(args.days), "oracle_aud": safe["cost_aud"], "floor_aud": floor["cost_aud"],
               "price_of_safety_pct": 100.0 * (safe["cost_aud"] / floor["cost_aud"] - 1.0),
               "floor_vvn_ac": floor["vvn"], "oracle_vvn_ac": safe["vvn"],
               "uncontrolled_vvn_ac_per_day": unc["vvn"] / len(args.days), "wall_s": wall_s}
        rows.append(row)
        print(f"{name:>24}: AC-safe oracle {row['oracle_aud']:9.2f} AUD, floor {row['floor_aud']:9.2f} AUD, "
              f"price of safety {row['price_of_safety_pct']:6.3f} %, floor AC VVN {row['floor_vvn_ac']:.0f}, "
              f"oracle AC VVN {row['oracle_vvn_ac']:.0f}, uncontrolled AC VVN per day "
              f"{row['uncontrolled_vvn_ac_per_day']:.1f} ({row['wall_s']:.0f} s)", flush=True)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        pd.DataFrame(rows).to_csv(args.out / "price_of_safety_tariffs.csv", index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
