"""Hyperparameter search with Optuna (the search rl-zoo3 uses), scored on validation days.

``evsafe tune --algo sacl --trials 20 --budget 100`` runs an Optuna study whose every trial
trains one run of ``algo`` for ``budget`` days on the train days *minus* the validation days
(``data.validation_days``, carved from the train split with ``ScenarioSet.carve_validation``)
and scores it on those validation days; the test days are never touched. The study lives in
``<out>/study.db`` (SQLite), so an interrupted search resumes where it stopped, and every
trial's run folder is kept in ``<out>/trials/``. ``<out>/trials.csv`` lists every finished trial
(parameters, validation metrics, objective) and ``<out>/best.yaml`` is the base config with the
best trial's parameters: ``evsafe train --config <out>/best.yaml``.

Objective (minimised), in AUD over the validation days:
``cost_aud + sigma_v * max(0, safety_cost - days * cost_limit)`` for ``sacl`` (the constraint
is part of the choice: a cheap but unsafe trial loses), and ``cost_aud`` for the others, with
``sigma_v = OBJECTIVE_COST_WEIGHT``. Optuna's TPE sampler is seeded (``--seed``): same seed, same
suggested parameters.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from evsafe import atomic
from evsafe.training.config import ExperimentConfig, with_overrides
from evsafe.training.evaluate import evaluate_run
from evsafe.training.run import train

#: AUD per unit of safety cost above SACL's budget in the tuning objective (the default
#: ``cost_penalty_mu`` of the penalty baselines, so both kinds of trade-off are priced alike).
OBJECTIVE_COST_WEIGHT = 10.0
#: Validation-day totals recorded for every trial (user attributes, ``trials.csv`` columns).
TRIAL_METRICS: tuple[str, ...] = ("cost_aud", "unfinished_kwh", "vvn", "vva_pu", "safety_cost")
#: Validation days used when the base config does not set ``data.validation_days``.
DEFAULT_VALIDATION_DAYS = 12


def suggest_params(trial: Any, algo: str) -> dict[str, Any]:
    """The search space (SB3 constructor keys of ``algos.<algo>``) for one trial."""
    params: dict[str, Any] = {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 1e-3, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.99, 0.995, 0.999, 1.0]),
        "n_steps": trial.suggest_categorical("n_steps", [1, 4, 8, 16]),
        "batch_size": trial.suggest_categorical("batch_size", [128, 256, 512]),
        "tau": trial.suggest_categorical("tau", [0.005, 0.01, 0.02]),
    }
    if algo in ("sac", "sacl"):
        params["ent_coef"] = trial.suggest_categorical("ent_coef", ["auto", 0.001, 0.003, 0.01])
    if algo == "ddpg":
        params["action_noise_sigma"] = trial.suggest_categorical("action_noise_sigma", [0.05, 0.1, 0.2, 0.3])
    if algo == "sacl":
        params["lambda_lr"] = trial.suggest_float("lambda_lr", 1e-4, 1e-2, log=True)
    return params


@dataclass(frozen=True)
class TuneOptions:
    """Options of ``evsafe tune``.

    Attributes:
        algo: ``sacl``, ``sac`` or ``ddpg``.
        trials: trials to run now (on top of those already in the study).
        budget_days: training days per trial.
        seed: seed of the sampler and of every trial's training run.
    """

    algo: str = "sacl"
    trials: int = 10
    budget_days: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("trials", "budget_days"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"tune: {name} must be an integer >= 1, got {value!r}")


def trial_config(base: ExperimentConfig, algo: str, params: Mapping[str, Any], budget_days: int,
                 seed: int) -> ExperimentConfig:
    """``base`` with ``params`` for ``algo``, the budget, validation days and no checkpoints."""
    return with_overrides(
        base, algo=algo, seed=seed, episodes=budget_days, algo_params={algo: params},
        train={"eval_every_episodes": 0, "checkpoint_every_episodes": 0, "select_model": "final"},
        data={"validation_days": base.data.validation_days or DEFAULT_VALIDATION_DAYS},
        source=f"tune trial of {algo}")


def objective_value(algo: str, totals: Mapping[str, float], n_days: int, cost_limit: float | None) -> float:
    """The tuning objective of the module docstring, AUD."""
    value = float(totals["cost_aud"])
    if algo == "sacl" and cost_limit is not None:
        value += OBJECTIVE_COST_WEIGHT * max(0.0, float(totals["safety_cost"]) - n_days * cost_limit)
    return value


def tune(options: TuneOptions, out_dir: str | Path, base: ExperimentConfig | None = None):
    """Run (or continue) the study in ``out_dir``; returns the ``optuna.Study``."""
    try:
        import optuna  # optional extra (evsafe[tune])
    except ImportError:
        raise ValueError("evsafe tune needs Optuna: pip install 'evsafe[tune]'") from None

    base = base or ExperimentConfig()
    out = Path(out_dir)
    (out / "trials").mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=f"evsafe-{options.algo}", storage=f"sqlite:///{(out / 'study.db').resolve()}",
        load_if_exists=True, direction="minimize", sampler=optuna.samplers.TPESampler(seed=options.seed),
    )

    def objective(trial: Any) -> float:
        params = suggest_params(trial, options.algo)
        config = trial_config(base, options.algo, params, options.budget_days, options.seed)
        run_dir = out / "trials" / f"trial_{trial.number:03d}"
        if (run_dir / "run.json").exists():  # a trial interrupted earlier: start it afresh
            shutil.rmtree(run_dir)
        train(config, run_dir)
        result, _ = evaluate_run(run_dir, days="validation")
        totals = result.totals
        n_days = len(result.days)
        cost_limit = json.loads((run_dir / "run.json").read_text()).get("cost_limit")  # resolved d, per day
        for key in TRIAL_METRICS:
            trial.set_user_attr(key, float(totals[key]))
        trial.set_user_attr("run_dir", str(run_dir.relative_to(out)))
        return objective_value(options.algo, totals, n_days, cost_limit)

    study.optimize(objective, n_trials=options.trials)
    _write_summary(study, out, base, options)
    return study


def _write_summary(study: Any, out: Path, base: ExperimentConfig, options: TuneOptions) -> None:
    done = [t for t in study.trials if t.value is not None]
    keys = sorted({k for t in done for k in t.params})
    buffer = io.StringIO()
    w = csv.writer(buffer)
    w.writerow(["number", "objective", *keys, *TRIAL_METRICS, "run_dir"])
    for t in done:
        w.writerow([t.number, t.value, *[t.params.get(k) for k in keys],
                    *[t.user_attrs.get(k) for k in (*TRIAL_METRICS, "run_dir")]])
    atomic.write_text(out / "trials.csv", buffer.getvalue())
    if done:
        # the base config with the best parameters and the tuned budget: it keeps the base's data
        # (all train days unless the base held some out) and its evaluation / checkpoint cadence
        best = with_overrides(base, algo=options.algo, seed=options.seed, episodes=options.budget_days,
                              algo_params={options.algo: suggest_fixed(study.best_trial, options.algo)},
                              source="best trial")
        raw = best.to_dict()
        atomic.write_text(out / "best.yaml",
            f"# best trial {study.best_trial.number} of {len(done)} (objective {study.best_value:.2f} AUD on "
            f"validation days), evsafe tune --algo {options.algo}\n" + yaml.safe_dump(raw, sort_keys=False))


def suggest_fixed(trial: Any, algo: str) -> dict[str, Any]:
    """The SB3 parameters of a finished trial of ``algo`` (what :func:`suggest_params` suggested)."""
    import optuna  # optional extra (evsafe[tune])

    return suggest_params(optuna.trial.FixedTrial(trial.params), algo)
