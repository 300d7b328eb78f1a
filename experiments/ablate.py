"""Ablation / screening runner: train variants of the built-in settings for several seeds and
score each on the validation days carved from the train split (never the test days).

    python experiments/ablate.py --variants default,power_actions --algos sac,sacl --seeds 0,1,2 \
        --episodes 200 --workers 2 --out results/ablation
    python experiments/ablate.py --references [--preset stressed_spot]

``--config FILE`` (an evsafe experiment YAML; default: the built-in ``ExperimentConfig()``) is
the base settings every variant changes; ``--preset`` (default: the base's ``data.preset``) sets
the scenario preset of the references and of every run. The validation days are
``min(12, the base's data.validation_days)``, so a small test config stays small.

Each variant is a named set of overrides (``VARIANTS`` below: env keys, algorithm keys, train
keys). Prints and appends one row per run to ``<out>/ablation.csv`` (variant, algo, seed,
validation cost AUD, unfinished kWh, VVN, VVA p.u., wall seconds), then the mean ± sample std per
(variant, algo). Same seed, same numbers.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from evsafe.training.config import ExperimentConfig

#: Validation days carved from the 60 train days of the embedded default (the rest train); a
#: base config with fewer keeps its own.
VALIDATION_DAYS = 12

#: Named override sets, each one lever changed from the built-in defaults
#: (evsafe.training.config: DEFAULT_ENV, TrainConfig, ALGO_TABLE): {"env": {...}, "algos":
#: {algo: {...}}, "train": {...}}. "default" is the chosen formulation.
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "power_actions": {"env": {"action_mode": "power"}},
    "deadline_v2g": {"env": {"action_mode": "deadline"}},
    "deadline_store": {"env": {"action_mode": "deadline_store"}},
    "deadline_store_per_charger": {"env": {"action_mode": "deadline_store", "action_granularity": "charger"},
                                   "train": {"features": "flat"}},
    "deadline_store_charger_shared": {"env": {"action_mode": "deadline_store", "action_granularity": "charger"},
                                      "train": {"features": "charger_shared"}},
    "charger_shared": {"env": {"action_granularity": "charger"}, "train": {"features": "charger_shared"}},
    "paper_observation": {"env": {"observation": "paper"}},
    "per_charger_actions": {"env": {"action_granularity": "charger"}},
    "fleet_action": {"env": {"action_granularity": "fleet"}},
    "agent_trading": {"env": {"trading": "agent"}},
    "no_energy_credit": {"train": {"energy_credit_aud_per_kwh": 0.0}},
    "entropy_0.01": {"algos": {"sac": {"ent_coef": 0.01}, "sacl": {"ent_coef": 0.01}}},
    "one_env": {"train": {"n_envs": 1}},
    "gamma_1": {"algos": {a: {"gamma": 1.0} for a in ("sac", "sacl", "ddpg")}},
    "lambda_network": {"algos": {"sacl": {"lambda_model": "network", "lambda_lr": 1.0e-4}}},
    "lambda_lr_0.01": {"algos": {"sacl": {"lambda_lr": 0.01}}},
    "lambda_init_10": {"algos": {"sacl": {"lambda_init": 10.0, "lambda_lr": 0.01}}},
    "demos_oracle": {"train": {"demonstrations": "oracle"}},
    "station_pooling": {"train": {"features": "station_pooling"}},
    "station_pooling_batched": {"train": {"features": "station_pooling", "vec_env": "batched"}},
    "batched_env": {"train": {"vec_env": "batched"}},
    "station_summary": {"train": {"features": "station_summary"}},
    "cost_limit_fraction_0.05": {"algos": {"sacl": {"cost_limit_fraction": 0.05}}},
    "cost_limit_fraction_0.02": {"algos": {"sacl": {"cost_limit_fraction": 0.02}}},
    "station_summary_n_steps_1": {"train": {"features": "station_summary"},
                                  "algos": {a: {"n_steps": 1} for a in ("sac", "sacl", "ddpg")}},
    "gradient_steps_2": {"algos": {a: {"gradient_steps": 2} for a in ("sac", "sacl", "ddpg")}},
    "gamma_0.95": {"algos": {a: {"gamma": 0.95} for a in ("sac", "sacl", "ddpg")}},
    "n_steps_1": {"algos": {a: {"n_steps": 1} for a in ("sac", "sacl", "ddpg")}},
    "demos_oracle_lambda_lr_0.01": {"train": {"demonstrations": "oracle"}, "algos": {"sacl": {"lambda_lr": 0.01}}},
    "residual_mpc": {"train": {"base": "mpc"}},
    "residual_mpc_credit_0.14": {"train": {"base": "mpc", "energy_credit_aud_per_kwh": 0.14}},
    "residual_mpc_credit_0": {"train": {"base": "mpc", "energy_credit_aud_per_kwh": 0.0}},
    "residual_mpc_credit_0.14_n16": {"train": {"base": "mpc", "energy_credit_aud_per_kwh": 0.14},
                                     "algos": {a: {"n_steps": 16} for a in ("sac", "sacl", "ddpg")}},
    "residual_mpc_credit_0.14_g4": {"train": {"base": "mpc", "energy_credit_aud_per_kwh": 0.14},
                                    "algos": {a: {"gradient_steps": 4} for a in ("sac", "sacl", "ddpg")}},
    "residual_mpc_credit_0.14_n16_g4": {"train": {"base": "mpc", "energy_credit_aud_per_kwh": 0.14},
                                        "algos": {a: {"n_steps": 16, "gradient_steps": 4} for a in ("sac", "sacl", "ddpg")}},
    "residual_mpc_credit_0.14_scale_0.1": {"train": {"base": "mpc", "energy_credit_aud_per_kwh": 0.14,
                                                     "residual_scale": 0.1}},
    "mpc_tuning": {"train": {"base": "mpc", "base_route": "mpc_tuning"}},
    "demos_oracle_warm": {"train": {"demonstrations": "oracle", "demo_critic_steps": 8000},
                          "algos": {a: {"learning_starts": 0} for a in ("sac", "sacl", "ddpg")}},
}


def base_config(path: str | Path | None) -> ExperimentConfig:
    """The experiment YAML at ``path`` (:func:`evsafe.training.config.load_config`), or the
    built-in ``ExperimentConfig()`` when ``path`` is ``None``."""
    from evsafe.training.config import ExperimentConfig, load_config

    return ExperimentConfig() if path is None else load_config(path)


def data_overrides(preset: str | None, base: ExperimentConfig) -> dict[str, Any]:
    """The ``data`` overrides of every run and of the references on ``base``: the validation days
    (:data:`VALIDATION_DAYS`, or the base's own when fewer), and the preset (``None``: the base's)."""
    return {"validation_days": min(VALIDATION_DAYS, base.data.validation_days),
            **({} if preset is None else {"preset": preset})}


def run_one(spec: dict[str, Any]) -> dict[str, Any]:
    from evsafe.training.config import with_overrides
    from evsafe.training.evaluate import evaluate_run
    from evsafe.training.run import train_or_resume

    variant = VARIANTS[spec["variant"]]
    base = base_config(spec.get("config"))
    config = with_overrides(
        base, algo=spec["algo"], seed=spec["seed"], episodes=spec["episodes"],
        env=variant.get("env"), data=data_overrides(spec.get("preset"), base),
        train={"eval_every_episodes": spec.get("eval_every", 0), "checkpoint_every_episodes": 0,
               # the variants are scored on the validation days: no model selection on them
               "select_model": "final", **variant.get("train", {})},
        algo_params={spec["algo"]: variant.get("algos", {}).get(spec["algo"], {})},
        source=f"variant {spec['variant']}")
    run_dir = Path(spec["out"]) / f"{spec['variant']}_{spec['algo']}_seed{spec['seed']}_{spec['episodes']}d"
    t0 = time.time()
    train_or_resume(config, run_dir)
    result, _ = evaluate_run(run_dir, days="validation")
    tot = result.totals
    return {"variant": spec["variant"], "algo": spec["algo"], "seed": spec["seed"], "episodes": spec["episodes"],
            "cost_aud": round(float(tot["cost_aud"]), 2), "unfinished_kwh": round(float(tot["unfinished_kwh"]), 2),
            "vvn": int(tot["vvn"]), "vva_pu": round(float(tot["vva_pu"]), 5), "wall_s": round(time.time() - t0, 1)}


class TrackedPlans:
    """A policy in the learners' action space that tracks given charger plans (day name -> kW,
    ``(T, n_chargers)``) with :func:`evsafe.algos.demonstrations.tracking_action`."""

    def __init__(self, plans: dict[str, Any]) -> None:
        self.plans = plans

    def begin_day(self, env: Any) -> None:
        self.env, self.plan = env, self.plans[env.scenario.name]

    def act(self, obs: Any) -> Any:
        from evsafe.algos.demonstrations import tracking_action

        return tracking_action(self.env, self.plan[self.env.t])


def references(preset: str | None = None, config_path: str | Path | None = None) -> list[dict[str, Any]]:
    """The reference policies, constant actions and the AC-safe oracle tracked in the learners'
    action space (the default formulation), on the same validation days: what a trained policy
    must beat to have learned anything, and what its action space can express. ``config_path``:
    the base experiment YAML (``None``: the built-in settings)."""
    import numpy as np

    from evsafe import evaluate
    from evsafe.evaluation import baseline_policy
    from evsafe.training.builders import build_scenarios
    from evsafe.training.config import with_overrides

    base = base_config(config_path)
    config = with_overrides(base, data=data_overrides(preset, base), source="references")
    scenarios = build_scenarios(config)
    rows = []

    def row(policy: str, tot: Any) -> dict[str, Any]:
        return {"policy": policy, "cost_aud": round(float(tot["cost_aud"]), 2),
                "unfinished_kwh": round(float(tot["unfinished_kwh"]), 2), "vvn": int(tot["vvn"])}

    paper_env = config.env.replace(action_mode="power", action_granularity="charger", trading="agent")
    plans = {}
    for name in ("uncontrolled", "rule_based", "oracle", "oracle_unconstrained"):
        policy = baseline_policy(name)
        rows.append(row(name, evaluate(policy, scenarios, config=paper_env).totals))
        if name == "oracle":  # one schedule per day, in the order the days were played
            plans = {day.name: s.p_kw for day, s in zip(scenarios.days("test"), policy.schedules, strict=True)}
    from evsafe.envs import EVChargingGridEnv

    n_act = EVChargingGridEnv(config=config.env, scenarios=scenarios).action_space.shape
    for c in (-1.0, -0.5, 0.0, 0.5, 1.0):
        tot = evaluate(lambda obs, c=c: np.full(n_act, c), scenarios, config=config.env).totals
        rows.append(row(f"constant {c:+g} (default formulation)", tot))
    rows.append(row("AC-safe oracle tracked in the default formulation (tracking_action)",
                    evaluate(TrackedPlans(plans), scenarios, config=config.env).totals))
    return rows


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    from evsafe.sweep import map_runs

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variants", default="", help=f"comma-separated variants, of: {', '.join(VARIANTS)}")
    p.add_argument("--references", action="store_true", help="print the reference policies on the validation days")
    p.add_argument("--config", default=None,
                   help="evsafe experiment YAML, the base settings (default: the built-in ExperimentConfig())")
    p.add_argument("--preset", default=None, help="scenario preset (default: the base config's data.preset)")
    p.add_argument("--algos", default="sac", help="comma-separated algorithms")
    p.add_argument("--seeds", default="0", help="comma-separated seeds")
    p.add_argument("--episodes", type=int, default=200, help="training days per run")
    p.add_argument("--workers", type=int, default=2, help="parallel runs (processes)")
    p.add_argument("--out", default="results/ablation", help="folder for the run folders and ablation.csv")
    p.add_argument("--eval-every", type=int, default=0,
                   help="evaluate every this many training days (0: never): validation_curve.csv on the "
                        "validation days, learning_curve.csv on the test days (Fig. 5; not for choices)")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.references:
        for row in references(args.preset, args.config):
            print(row)
        if not args.variants:
            return 0
    specs = [{"variant": v, "algo": a, "seed": int(s), "episodes": args.episodes, "out": str(out),
              "eval_every": args.eval_every, "preset": args.preset, "config": args.config}
             for v in args.variants.split(",") for a in args.algos.split(",") for s in args.seeds.split(",")]
    for spec in specs:
        if spec["variant"] not in VARIANTS:
            raise SystemExit(f"unknown variant {spec['variant']!r}; known: {', '.join(VARIANTS)}")
    rows = map_runs(run_one, specs, workers=args.workers)
    path = out / "ablation.csv"
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        if new:
            w.writeheader()
        w.writerows(rows)
    for row in rows:
        print(row)
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["variant"], row["algo"]), []).append(row)
    for (variant, algo), rs in groups.items():
        c = np.array([r["cost_aud"] for r in rs])
        u = np.array([r["unfinished_kwh"] for r in rs])
        n = np.array([r["vvn"] for r in rs])
        ddof = 1 if len(rs) > 1 else 0  # sample std over seeds, as every table of the project
        print(f"{variant:>16} {algo:>5}  cost {c.mean():8.1f} ± {c.std(ddof=ddof):6.1f}  UD {u.mean():7.1f} ± "
              f"{u.std(ddof=ddof):6.1f}  VVN {n.mean():5.1f} ± {n.std(ddof=ddof):4.1f}  (n={len(rs)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
