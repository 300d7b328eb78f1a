"""Choose the safety filter's margin and AC flows on TRAIN days (never the test days).

For each setting (``ac_flows`` x ``margin_pu``) three action streams run through the filter on the
train days of the scenario preset, judged under exact AC:

* ``uncontrolled`` and ``rule_based`` (the reference policies, paper mapping);
* ``random``: uniform random actions in the training formulation (``deadline_g2v``, one action
  per station, greedy trading; seeded), the start of every learner's training.

Per (stream, setting) it reports the AC violations (bus-steps) in all, those at steps where the
filter met its limits (``not forced``: the ones a better prediction would remove; the rest are
forced by the deadline floor p_must or by the base load, ``filter_relaxed``), the steps whose
applied powers the filter could not verify by an AC flow, the mean AC headroom of the lowest bus
above ``V_lower`` at the steps where it acted without relaxing (how conservative it is, p.u.),
the energy it moved (kWh), cost (AUD) and unmet demand (kWh).

Selection rule: among the settings with no unforced violation and no unverified step on any
stream, the one with the least mean headroom summed over the streams (ties: fewer flows, then
the larger margin). It also reports, at the chosen setting, ``protect_demand: false`` (voltage
before demand).

    python experiments/calibrate_safety_filter.py [--preset stressed] [--days 60] [--quick]

Prints markdown tables; about 5 minutes on one core for the full grid on the stressed preset.
``--days 1 --quick`` is a smoke run (the scenario set is always the full embedded default,
``ScenarioSet.default(seed=0)``; ``--days`` limits the train days played).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from evsafe.baselines import rule_based, uncontrolled
from evsafe.data import ScenarioSet
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.safety import SafetyFilter
from evsafe.training.config import DEFAULT_ENV

GRID = [(0, m) for m in (5e-4, 1e-3, 2e-3, 5e-3, 1e-2)] + \
       [(k, m) for k in (2, 3, 4) for m in (0.0, 1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3)]
QUICK_GRID = [(0, 2e-3), (3, 1e-4), (4, 0.0), (4, 5e-5), (4, 1e-4), (4, 5e-4)]


class RandomPolicy:
    """Uniform random actions in [-1, 1] from a seeded generator (one per env action)."""

    def __init__(self, n_actions: int, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.n = n_actions

    def begin_day(self, env) -> None:
        pass

    def act(self, obs) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, self.n)


def run_stream(stream: str, scenarios, n_days: int, **filter_kw) -> dict[str, float]:
    """One action stream over the first ``n_days`` train days behind the filter (``filter_kw``)."""
    if stream == "random":
        env0 = EVChargingGridEnv(scenarios=scenarios, **DEFAULT_ENV)
        policy = RandomPolicy(env0.action_space.shape[0])
    else:
        env0 = EVChargingGridEnv(scenarios=scenarios, voltage_model="ac")
        policy = {"uncontrolled": uncontrolled, "rule_based": rule_based}[stream]()
    env = SafetyFilter(env0, **filter_kw) if filter_kw else env0
    base = env.unwrapped
    out = dict(vvn=0.0, unforced=0.0, unverified=0.0, shift_kwh=0.0, cost=0.0, ud=0.0, steps=0.0, active=0.0)
    headroom = []
    start = time.process_time()
    for day in range(n_days):
        obs, _ = env.reset(options={"split": "train", "day": day})
        policy.begin_day(base)
        done = False
        while not done:
            obs, reward, done, _, info = env.step(policy.act(obs))
            out["steps"] += 1
            out["vvn"] += info["vvn"]
            out["cost"] -= reward
            out["ud"] += info["unmet_kwh"]
            if "filter_active" not in info:
                continue
            out["unforced"] += info["vvn"] * (not info["filter_relaxed"])
            out["unverified"] += info["filter_verified"] is False
            out["shift_kwh"] += info["filter_shift_kw"] * base.dt_h
            out["active"] += info["filter_active"]
            if info["filter_active"] and not info["filter_relaxed"]:
                headroom.append(info["filter_v_min_actual_pu"] - base.config.v_lower)
    out["headroom_pu"] = float(np.mean(headroom)) if headroom else 0.0
    out["steps_per_s"] = out["steps"] / (time.process_time() - start)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="stressed", help="scenario preset (default: stressed)")
    parser.add_argument("--days", type=int, default=60,
                        help="train days played, from the first (default 60: all of the embedded default's)")
    parser.add_argument("--quick", action="store_true", help="a six-setting grid")
    args = parser.parse_args(argv)
    scenarios = ScenarioSet.default(seed=0, preset=args.preset)
    n_days = min(args.days, len(scenarios.days("train")))
    streams = ("uncontrolled", "rule_based", "random")
    print(f"train days: {n_days} of preset {args.preset!r} (ScenarioSet.default(seed=0)), judged under exact AC\n")
    print("| stream | unfiltered VVN | unfiltered cost (AUD) |")
    print("|---|---|---|")
    for stream in streams:
        r = run_stream(stream, scenarios, n_days)
        print(f"| {stream} | {r['vvn']:.0f} | {r['cost']:.1f} |")
    print("\n| ac_flows | margin (p.u.) | stream | VVN | not forced | unverified steps | mean headroom (p.u.) "
          "| moved (kWh) | cost (AUD) | UD (kWh) | steps/s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    results = {}
    for flows, margin in (QUICK_GRID if args.quick else GRID):
        results[(flows, margin)] = {}
        for stream in streams:
            r = run_stream(stream, scenarios, n_days, ac_flows=flows, margin_pu=margin)
            results[(flows, margin)][stream] = r
            print(f"| {flows} | {margin:g} | {stream} | {r['vvn']:.0f} | {r['unforced']:.0f} | {r['unverified']:.0f} | "
                  f"{r['headroom_pu']:.2e} | {r['shift_kwh']:.0f} | {r['cost']:.1f} | {r['ud']:.1f} | "
                  f"{r['steps_per_s']:.0f} |", flush=True)
    ok = [k for k, v in results.items() if all(s["unforced"] == 0 and s["unverified"] == 0 for s in v.values())]
    if not ok:
        print("\nno setting has zero unforced violations and zero unverified steps on every stream")
        return 0
    chosen = min(ok, key=lambda k: (sum(s["headroom_pu"] for s in results[k].values()), k[0], -k[1]))
    print(f"\nchosen: ac_flows = {chosen[0]}, margin_pu = {chosen[1]:g} (least summed mean headroom "
          f"{sum(s['headroom_pu'] for s in results[chosen].values()):.2e} p.u. among {len(ok)} settings with no "
          f"unforced violation and no unverified step)")
    print("\nvoltage before demand (protect_demand: false) at the chosen setting:\n")
    print("| stream | VVN | UD (kWh) | cost (AUD) |")
    print("|---|---|---|---|")
    for stream in streams:
        r = run_stream(stream, scenarios, n_days, ac_flows=chosen[0], margin_pu=chosen[1], protect_demand=False)
        print(f"| {stream} | {r['vvn']:.0f} | {r['ud']:.1f} | {r['cost']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
