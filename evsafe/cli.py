"""The ``evsafe`` command line.

    evsafe train --algo sacl|sac|ddpg [--config FILE] [--seed N] [--timesteps N | --episodes N] [--preset P]
                 [--beta B] [--voltage-model lindistflow|ac] [--safety-filter] [--data-dir DIR] [--out DIR]
                 [--network NAME] [--n-envs K] [--base none|mpc|rule_based|uncontrolled] [--resume RUN_DIR]
    evsafe evaluate RUN_DIR|MODEL [--voltage-model ...] [--safety-filter | --no-safety-filter] [--out DIR] [--no-progress]
    evsafe baseline uncontrolled|rule_based|mpc|oracle|oracle_unconstrained [--config FILE] [--preset P] [--network NAME]
                    [--voltage-model ...] [--safety-filter] [--data-dir DIR] [--out DIR] [--no-progress]
    evsafe reproduce [--quick] [--seeds N] [--preset paper|stressed|stressed_spot] [--workers N] [--backend local|ray] [--out DIR]
                     [--no-safety-filter] [--filtered-training-seeds N] [--residual-base mpc|none|...]
    evsafe tune --algo sacl|sac|ddpg [--trials N] [--budget DAYS] [--seed N] [--config FILE] [--out DIR]
    evsafe stress POLICY|RUN_DIR ... [--faults a,b] [--safety-filter | --no-safety-filter] [--days N] [--workers N] [--out DIR]
    evsafe config [--config FILE] [--algo A] [--preset P]   # print every resolved setting as YAML

``evaluate``, ``baseline`` and ``reproduce`` judge safety under exact AC (``--voltage-model`` of
``evaluate`` / ``baseline`` changes it) with LinDistFlow's VVN / VVA beside. ``--preset`` picks the
scenario preset (``stressed_spot``, the default, ``stressed`` or ``paper``; evsafe.data.presets).
``--safety-filter`` puts the voltage safety filter (evsafe.safety, docs/safety.md) between the policy
and the grid, with the config's ``safety_filter:`` settings: in training (``train``), at evaluation
(``evaluate``: default as the run trained; ``baseline``). ``train``, ``evaluate``, ``baseline`` and ``reproduce`` show a progress bar on stderr (``--no-progress`` hides
it); the tables go to stdout.

Every bad input (missing file, unknown algorithm, invalid config, a folder that is not a
run) ends with one line ``evsafe: error: ...`` on stderr and exit status 2, no traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

import evsafe.reproduce  # the module: its reproduce() is looked up at call time (tests replace it)
import evsafe.stress
from evsafe.data.presets import PRESET_NAMES
from evsafe.evaluation import BASELINE_POLICIES
from evsafe.grid.network import NETWORK_NAMES
from evsafe.grid.voltage import TRAINING_VOLTAGE_MODELS, VOLTAGE_MODELS
from evsafe.training.config import (
    ALGOS,
    BASE_ROUTES,
    RESIDUAL_BASES,
    ExperimentConfig,
    load_config,
    with_overrides,
)
from evsafe.training.evaluate import evaluate_baseline, evaluate_run
from evsafe.training.run import resume, train
from evsafe.tuning import TuneOptions, tune


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``evsafe: error: ...``, exit status 2)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"evsafe: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="evsafe", description="Safe RL for EV charging on distribution grids.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("train", help="train SACL, SAC or DDPG on the grid env")
    p.add_argument("--algo", choices=ALGOS, help="algorithm (default: the config's, else sacl)")
    _add_common(p)
    p.add_argument("--seed", type=int)
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--timesteps", type=int, help="total env steps (overrides --episodes)")
    budget.add_argument("--episodes", type=int, help="training episodes (one scenario day each)")
    p.add_argument("--beta", type=float, help="VVN/VVA trade-off weight of the safety cost, in [0, 1]")
    p.add_argument("--voltage-model", dest="train_voltage_model", choices=TRAINING_VOLTAGE_MODELS,
                   help="voltage model used in training")
    p.add_argument("--safety-filter", action=argparse.BooleanOptionalAction, default=None,
                   help="train behind the voltage safety filter (config's safety_filter settings; default: "
                        "the config's safety_filter.enabled)")
    p.add_argument("--n-envs", type=int, metavar="K",
                   help="env copies stepped together (train.n_envs; K > 1 steps them in one "
                        "BatchedEVChargingGrid unless train.vec_env says otherwise or the safety filter is on)")
    p.add_argument("--base", choices=RESIDUAL_BASES,
                   help="train a residual learner on this reference policy (train.base: one correction per station "
                        "on the base's charger powers, the untrained policy is the base; default: the config's, none)")
    p.add_argument("--base-route", choices=BASE_ROUTES,
                   help="with --base mpc: correction (the config's default) or mpc_tuning (train.base_route: the "
                        "learner sets the MPC's voltage margin and buy-price forecast correction each step)")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run from its last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    p = sub.add_parser("evaluate", help="evaluate a trained model on the test days")
    p.add_argument("model", help="a run folder (with model.zip) or a model .zip beside its config.yaml")
    p.add_argument("--voltage-model", choices=VOLTAGE_MODELS, default="ac",
                   help="voltage model that judges safety (default: ac; LinDistFlow columns are reported beside)")
    p.add_argument("--safety-filter", action=argparse.BooleanOptionalAction, default=None,
                   help="evaluate behind the voltage safety filter (the run's safety_filter settings); default: "
                        "as the run trained")
    p.add_argument("--out", help="folder for the CSV and markdown tables (default: RUN_DIR/evaluation/<model>, "
                                 "<model>_filter when filtered)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar over the test days")

    p = sub.add_parser("baseline", help="evaluate a reference policy on the test days")
    p.add_argument("policy", choices=BASELINE_POLICIES)
    _add_common(p)
    p.add_argument("--voltage-model", choices=VOLTAGE_MODELS, default="ac",
                   help="voltage model that judges safety (default: ac; LinDistFlow columns are reported beside)")
    p.add_argument("--safety-filter", action=argparse.BooleanOptionalAction, default=None,
                   help="run the policy behind the voltage safety filter (config's safety_filter settings; "
                        "default: the config's safety_filter.enabled)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar over the test days")

    p = sub.add_parser("reproduce", help="the Table I sweep: SACL, SAC, DDPG over seeds plus the reference policies")
    p.add_argument("--config", help="experiment YAML of the settings it changes (default: the built-in settings; evsafe config prints them)")
    p.add_argument("--quick", action="store_true", help="small budget that finishes in minutes")
    p.add_argument("--seeds", type=int, help="number of seeds per algorithm")
    p.add_argument("--workers", type=int,
                   help="parallel runs (local backend; CPUs of a local Ray instance); "
                        "default: the number of CPU cores this process may use")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", help="Ray cluster address (ray backend); default starts a local Ray")
    p.add_argument("--episodes", type=int, help="override the training episodes of every run")
    p.add_argument("--no-beta-sweep", action="store_true", help="skip the beta in {0, 0.5, 1} sweep (Fig. 4)")
    p.add_argument("--no-safety-filter", action="store_true",
                   help="skip the +filter rows (every learner, uncontrolled, rule_based and mpc behind the safety filter)")
    p.add_argument("--filtered-training-seeds", type=int,
                   help="seeds of SACL and SAC also trained behind the safety filter (Fig. 6); default 1, 0 skips")
    p.add_argument("--residual-base", choices=RESIDUAL_BASES, default="mpc",
                   help="also train every algorithm as a residual learner on this reference policy "
                        "(rows '<algo> (residual on <base>)'); default mpc, none skips")
    p.add_argument("--data-dir", help="real data folder (acn/, aemo/, elia/); default: embedded scenarios")
    _add_preset(p)
    p.add_argument("--out", default="results", help="results folder (default: ./results)")
    p.add_argument("--no-progress", action="store_true", help="hide the bar of finished sweep runs")

    p = sub.add_parser("tune", help="Optuna hyperparameter search scored on validation days carved from train")
    p.add_argument("--algo", choices=ALGOS, default="sacl")
    p.add_argument("--trials", type=int, default=10, help="trials to run now (default: 10)")
    p.add_argument("--budget", type=int, default=100, help="training days per trial (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampler and of every trial's run")
    p.add_argument("--config", help="base experiment YAML (default: the built-in settings)")
    p.add_argument("--out", help="study folder (default: runs/tune_<algo>); an existing study resumes")

    p = sub.add_parser("stress", help="policies with and without the safety filter under grid and data faults, judged under exact AC")
    p.add_argument("policies", nargs="+", metavar="POLICY",
                   help=f"reference policies ({', '.join(BASELINE_POLICIES)}) and / or run folders")
    p.add_argument("--faults", default=",".join(evsafe.stress.FAULTS),
                   help=f"comma-separated faults (default: all: {', '.join(evsafe.stress.FAULTS)}; docs/safety.md)")
    p.add_argument("--safety-filter", action=argparse.BooleanOptionalAction, default=None,
                   help="only with (--safety-filter) or only without (--no-safety-filter) the filter; default both")
    p.add_argument("--days", type=int, metavar="N", help="only the first N test days (default: all)")
    p.add_argument("--workers", type=int, default=1, help="parallel evaluations (default: 1)")
    p.add_argument("--config", help="experiment YAML of the reference policies' settings (run folders use their own)")
    _add_preset(p)
    p.add_argument("--out", default="results/stress", help="folder for stress.csv and stress.md (default: results/stress)")
    p.add_argument("--no-progress", action="store_true", help="hide the bar of finished evaluations")

    p = sub.add_parser("config", help="print every setting of the built-in (or --config) experiment as YAML")
    p.add_argument("--config", help="experiment YAML that changes some settings (default: none, the built-in ones)")
    p.add_argument("--algo", choices=ALGOS, help="the run's algorithm (default: the config's, else sacl)")
    _add_preset(p)
    return parser


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="experiment YAML file (see experiments/)")
    p.add_argument("--network", choices=NETWORK_NAMES,
                   help="distribution network (env.network; default: the config's, else case33bw; docs/networks.md)")
    p.add_argument("--data-dir", help="real data folder (acn/, aemo/, elia/); default: embedded scenarios")
    _add_preset(p)
    p.add_argument("--out", help="output folder")


def _add_preset(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=PRESET_NAMES,
                   help="scenario preset: station layout, base-load level and buy tariff (default: the config's, else stressed_spot)")


def _config(args: argparse.Namespace) -> ExperimentConfig:
    config = load_config(args.config) if getattr(args, "config", None) else ExperimentConfig()
    return with_overrides(
        config, algo=getattr(args, "algo", None), seed=getattr(args, "seed", None),
        timesteps=getattr(args, "timesteps", None), episodes=getattr(args, "episodes", None),
        beta=getattr(args, "beta", None), voltage_model=getattr(args, "train_voltage_model", None),
        data_dir=getattr(args, "data_dir", None), preset=getattr(args, "preset", None),
        safety_filter=({} if getattr(args, "safety_filter", None) is None else {"enabled": bool(args.safety_filter)}),
        env=({} if getattr(args, "network", None) is None else {"network": args.network}),
        train={**({} if getattr(args, "n_envs", None) is None else {"n_envs": args.n_envs}),
               **({} if getattr(args, "base", None) is None else {"base": args.base}),
               **({} if getattr(args, "base_route", None) is None else {"base_route": args.base_route})},
        source=args.config or "command line")


def _cmd_train(args: argparse.Namespace) -> int:
    if args.resume:
        run_dir = resume(args.resume, progress_bar=not args.no_progress)
    else:
        config = _config(args)
        out = Path(args.out) if args.out else _next_run_dir(Path("runs"), f"{config.algo}_seed{config.seed}")
        run_dir = train(config, out, progress_bar=not args.no_progress)
    print(f"run folder: {run_dir}")
    return 0


def _next_run_dir(root: Path, stem: str) -> Path:
    i = 1
    while (root / f"{stem}_{i}").exists():
        i += 1
    return root / f"{stem}_{i}"


def _cmd_evaluate(args: argparse.Namespace) -> int:
    _, out = evaluate_run(args.model, voltage_model=args.voltage_model, out_dir=args.out,
                          progress=not args.no_progress, safety_filter=args.safety_filter)
    print((out / "table.md").read_text().rstrip())
    print(f"tables written to {out}")
    return 0


def _cmd_baseline(args: argparse.Namespace) -> int:
    config = _config(args)
    filtered = args.safety_filter if args.safety_filter is not None else config.safety_filter.enabled
    name = args.policy + ("+filter" if filtered else "")
    out = Path(args.out) if args.out else Path("results") / "baselines" / name
    evaluate_baseline(args.policy, config, voltage_model=args.voltage_model, out_dir=out,
                      progress=not args.no_progress, safety_filter=filtered)
    print((out / "table.md").read_text().rstrip())
    print(f"tables written to {out}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    base = load_config(args.config) if args.config else None
    # --workers left out: ReproduceOptions' default (the cores available) applies
    workers = {} if args.workers is None else {"workers": args.workers}
    options = evsafe.reproduce.ReproduceOptions(
        quick=args.quick, seeds=args.seeds, backend=args.backend, address=args.address,
        episodes=args.episodes, beta_sweep=not args.no_beta_sweep, data_dir=args.data_dir, preset=args.preset,
        progress=not args.no_progress, safety_filter=not args.no_safety_filter,
        filtered_training_seeds=args.filtered_training_seeds, residual_base=args.residual_base, **workers,
    )
    table = evsafe.reproduce.reproduce(options, out_dir=Path(args.out), base_config=base)
    print(table)
    print(f"Table I in {Path(args.out) / 'table1.md'} (and table1.csv), figures and runs in {args.out}/")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    base = load_config(args.config) if args.config else None
    out = Path(args.out) if args.out else Path("runs") / f"tune_{args.algo}"
    study = tune(TuneOptions(algo=args.algo, trials=args.trials, budget_days=args.budget, seed=args.seed),
                 out, base=base)
    print(f"best trial {study.best_trial.number}: objective {study.best_value:.2f} AUD on validation days, "
          f"params {study.best_trial.params}")
    print(f"study in {out} (study.db, trials.csv, best.yaml)")
    return 0


def _cmd_stress(args: argparse.Namespace) -> int:
    filters = (False, True) if args.safety_filter is None else (bool(args.safety_filter),)
    if args.days is not None and args.days < 1:
        raise ValueError(f"--days must be >= 1, got {args.days}")
    days = None if args.days is None else range(args.days)
    faults = [name.strip() for name in args.faults.split(",") if name.strip()]
    table = evsafe.stress.stress(args.policies, _config(args), faults, filters=filters, days=days,
                                 workers=args.workers, out_dir=args.out, progress=not args.no_progress)
    print(evsafe.stress.stress_markdown(table))
    print(f"stress table in {Path(args.out) / 'stress.md'} (and stress.csv)")
    return 0


def _cmd_config(args: argparse.Namespace) -> int:
    print(yaml.safe_dump(_config(args).to_dict(), sort_keys=False), end="")
    return 0


COMMANDS = {
    "train": _cmd_train,
    "evaluate": _cmd_evaluate,
    "baseline": _cmd_baseline,
    "reproduce": _cmd_reproduce,
    "tune": _cmd_tune,
    "stress": _cmd_stress,
    "config": _cmd_config,
}


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (ValueError, FileNotFoundError) as err:
        message = " ".join(str(err).split())
        print(f"evsafe: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
