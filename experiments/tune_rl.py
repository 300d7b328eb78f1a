"""Hyperparameter screening for SACL / SAC / DDPG on the default scenarios (docs/tuning.md).

Each named setting is a set of overrides of the built-in ``DEFAULT_ALGOS`` (and optionally of
the env config); a run trains with :func:`evsafe.training.run.train` (one torch thread, no
periodic evaluation, no checkpoints) and then scores the final deterministic policy with
:func:`evsafe.evaluation.evaluate_run` on the 15 test days. One JSON line per run is appended
to ``--out`` (settings, Table I totals, wall time, last-10-episode training means).

    python experiments/tune_rl.py --episodes 40 sac_default sac_alpha01 ...
    python experiments/tune_rl.py --list

Run one process at a time on the shared 2-core machine.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import time
from pathlib import Path
from typing import Any

import torch

from evsafe.evaluation import evaluate_run
from evsafe.training.config import config_from_dict
from evsafe.training.run import train

#: name -> (algo, algo overrides, env overrides, cost_penalty_mu or None for the default)
SETTINGS: dict[str, tuple[str, dict[str, Any], dict[str, Any]]] = {}


def _add(name: str, algo: str, algo_over: dict[str, Any] | None = None, env_over: dict[str, Any] | None = None):
    SETTINGS[name] = (algo, dict(algo_over or {}), dict(env_over or {}))


# --- SAC (penalty baseline, mu = 10) ---------------------------------------------------------
_add("sac_default", "sac")
_add("sac_auto01", "sac", {"ent_coef": "auto_0.1"})
_add("sac_a001", "sac", {"ent_coef": 0.01})
_add("sac_a003", "sac", {"ent_coef": 0.03})
_add("sac_auto01_g2", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 2})
_add("sac_a001_g2", "sac", {"ent_coef": 0.01, "gradient_steps": 2})
_add("sac_auto01_g2_lr1e3", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 2, "learning_rate": 1e-3})
_add("sac_auto01_g2_gam995", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 2, "gamma": 0.995})
_add("sac_auto01_g2_ls480", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 2, "learning_starts": 480})
_add("sac_auto01_g4", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 4})
_add("sac_auto01_g4_lr1e3", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 4, "learning_rate": 1e-3})
_add("sac_auto01_g4_tau02", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 4, "tau": 0.02})
_add("sac_auto01_g4_tau05", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 4, "tau": 0.05})
_add("sac_auto01_g4_tau02_lr1e3", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 4, "tau": 0.02,
                                          "learning_rate": 1e-3})
_add("sac_auto01_g2_tau02_n8", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 2, "tau": 0.02, "n_steps": 8})
_add("sac_a001_tau02", "sac", {"ent_coef": 0.01, "tau": 0.02})
_add("sac_a001_gam095", "sac", {"ent_coef": 0.01, "gamma": 0.95})
_add("sac_a001_lr1e4", "sac", {"ent_coef": 0.01, "learning_rate": 1e-4})
_add("sac_a001_n8", "sac", {"ent_coef": 0.01, "n_steps": 8})
_add("sac_a001_sig3", "sac", {"ent_coef": 0.01}, {"sigma": 3.0})
_add("sac_a001_n8_sig3", "sac", {"ent_coef": 0.01, "n_steps": 8}, {"sigma": 3.0})
_add("sac_a001_n16_sig3", "sac", {"ent_coef": 0.01, "n_steps": 16}, {"sigma": 3.0})
_add("sac_a001_n32_sig3", "sac", {"ent_coef": 0.01, "n_steps": 32}, {"sigma": 3.0})
_add("sac_a001_n16", "sac", {"ent_coef": 0.01, "n_steps": 16})
_add("sac_a001_n16_sig3_g2", "sac", {"ent_coef": 0.01, "n_steps": 16, "gradient_steps": 2}, {"sigma": 3.0})
_add("sac_auto01_n16_sig3", "sac", {"ent_coef": "auto_0.1", "n_steps": 16}, {"sigma": 3.0})
_add("sac_auto01_g2_sig3", "sac", {"ent_coef": "auto_0.1", "gradient_steps": 2}, {"sigma": 3.0})

# --- SACL -------------------------------------------------------------------------------------
_add("sacl_default", "sacl")
_add("sacl_auto01_g2", "sacl", {"ent_coef": "auto_0.1", "gradient_steps": 2})
_add("sacl_auto01_g2_llr", "sacl", {"ent_coef": "auto_0.1", "gradient_steps": 2, "lambda_lr": 1e-3,
                                    "lambda_max": 20.0, "policy_kwargs": {"n_cost_critics": 2}})
_add("sacl_auto01_g2_llr_resc", "sacl", {"ent_coef": "auto_0.1", "gradient_steps": 2, "lambda_lr": 1e-3,
                                         "lambda_max": 20.0, "rescale_actor_loss": True,
                                         "policy_kwargs": {"n_cost_critics": 2}})

_add("sacl_a001_sig3_llr", "sacl", {"ent_coef": 0.01, "lambda_lr": 1e-3, "lambda_max": 20.0,
                                   "policy_kwargs": {"n_cost_critics": 2}}, {"sigma": 3.0})

# --- DDPG -------------------------------------------------------------------------------------
_add("ddpg_default", "ddpg")
_add("ddpg_g2", "ddpg", {"gradient_steps": 2})
_add("ddpg_n16_sig3", "ddpg", {"n_steps": 16}, {"sigma": 3.0})
_add("ddpg_s02_lr3e4", "ddpg", {"action_noise_sigma": 0.2, "learning_rate": 3e-4, "gradient_steps": 2})


def run_setting(name: str, episodes: int, seed: int, root: Path, extra_algo: dict[str, Any] | None = None,
                extra_env: dict[str, Any] | None = None) -> dict[str, Any]:
    algo, algo_over, env_over = SETTINGS[name]
    algo_over = {**algo_over, **(extra_algo or {})}
    env_over = {**env_over, **(extra_env or {})}
    config = config_from_dict({
        "algo": algo, "seed": seed, "env": env_over,
        "train": {"episodes": episodes, "eval_every_episodes": 0, "checkpoint_every_episodes": 0},
        "algos": {algo: algo_over},
    }, source=f"tune:{name}")
    run_dir = root / f"{name}_e{episodes}_s{seed}"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    start = time.perf_counter()
    train(config, run_dir)
    train_s = time.perf_counter() - start
    return score_run(run_dir, name, algo, episodes, seed, algo_over, env_over, train_s)


def score_run(run_dir: Path, name: str, algo: str, episodes: int, seed: int, algo_over: dict[str, Any],
              env_over: dict[str, Any], train_s: float | None) -> dict[str, Any]:
    """The JSON row of a finished run folder (Table I totals on the test days + training means)."""
    # evaluation under the training env settings (sigma included): the Table I totals
    result, _ = evaluate_run(run_dir)
    t = result.totals
    with (run_dir / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    last = rows[-10:]
    row = {
        "name": name, "algo": algo, "episodes": episodes, "seed": seed, "algo_overrides": algo_over,
        "env_overrides": env_over, "cost_aud": round(float(t["cost_aud"]), 1),
        "unfinished_kwh": round(float(t["unfinished_kwh"]), 1), "vvn": int(round(float(t["vvn"]))),
        "vva_pu": round(float(t["vva_pu"]), 4), "energy_cost_aud": round(float(t["energy_cost_aud"]), 1),
        "sold_kwh": round(float(t["sold_kwh"]), 1),
        "train_wall_s": None if train_s is None else round(train_s, 1),
        "train_last10_reward_aud": round(sum(float(r["reward_aud"]) for r in last) / len(last), 1),
        "train_last10_cost": round(sum(float(r["cost"]) for r in last) / len(last), 3),
        "train_last10_unmet_kwh": round(sum(float(r["unmet_kwh"]) for r in last) / len(last), 1),
    }
    row.update(charger_energy_kwh(run_dir))
    if algo == "sacl":
        from evsafe.algos import SACLagrangian

        row["lambda_final"] = round(SACLagrangian.load(run_dir / "model.zip", device="cpu").lagrange_multiplier, 3)
    return row


def charger_energy_kwh(run_dir: Path) -> dict[str, float]:
    """Energy the final deterministic policy charges into / discharges (V2G) out of the EVs over
    the test days, kWh at the charger (sum of positive / negative ``info["charger_kw"]`` x dt)."""
    import numpy as np

    from evsafe.training.config import load_config
    from evsafe.training.run import build_scenarios, load_model, make_env

    config = load_config(run_dir / "config.yaml")
    model = load_model(run_dir)
    env = make_env(config, build_scenarios(config), split="test", penalise=False).unwrapped
    charged = discharged = 0.0
    for day in range(len(env.scenarios.days("test"))):
        obs, _ = env.reset(options={"split": "test", "day": day})
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, done, _, info = env.step(action)
            p = np.asarray(info["charger_kw"])
            charged += float(p[p > 0].sum()) * env.dt_h
            discharged += float(-p[p < 0].sum()) * env.dt_h
    return {"charged_kwh": round(charged, 1), "v2g_kwh": round(discharged, 1)}


def markdown_table(path: Path) -> str:
    """The JSON lines of ``path`` as the markdown table of docs/tuning.md."""
    lines = ["| setting | algo | episodes | seed | overrides (algo; env) | cost AUD (sigma 1) | cost AUD (run's sigma) | UD kWh | VVN | VVA p.u. "
             "| charged kWh | V2G kWh | lambda | train s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for raw in path.read_text().splitlines():
        r = json.loads(raw)
        over = ", ".join(f"{k}={v}" for k, v in r["algo_overrides"].items()) or "built-in"
        if r["env_overrides"]:
            over += "; " + ", ".join(f"{k}={v}" for k, v in r["env_overrides"].items())
        # same policy scored with the default sigma = 1 AUD/kWh: cost - (sigma - 1) UD
        sigma = float(r["env_overrides"].get("sigma", 1.0))
        cost1 = round(r["cost_aud"] - (sigma - 1.0) * r["unfinished_kwh"], 1)
        lines.append(f"| {r['name']} | {r['algo']} | {r['episodes']} | {r['seed']} | {over} | {cost1} | {r['cost_aud']} "
                     f"| {r['unfinished_kwh']} | {r['vvn']} | {r['vva_pu']} | {r.get('charged_kwh', '-')} "
                     f"| {r.get('v2g_kwh', '-')} | {r.get('lambda_final', '-')} | {r['train_wall_s'] or '-'} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("names", nargs="*")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--root", default="/tmp/tune/runs")
    parser.add_argument("--out", default="/tmp/tune/results.jsonl")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--table", action="store_true", help="print --out as a markdown table and exit")
    args = parser.parse_args()
    if args.list:
        for name, spec in SETTINGS.items():
            print(name, spec)
        return
    if args.table:
        print(markdown_table(Path(args.out)))
        return
    torch.set_num_threads(1)
    root = Path(args.root)
    root.mkdir(parents=True, exist_ok=True)
    for name in args.names:
        if name not in SETTINGS:
            raise ValueError(f"unknown setting {name!r}; see --list")
        row = run_setting(name, args.episodes, args.seed, root)
        with open(args.out, "a") as f:
            f.write(json.dumps(row) + "\n")
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
