"""The Table I sweep: SACL, SAC and DDPG over several seeds plus the three reference
policies, all evaluated on the same test days, with the paper's figures.

Every training run is a :class:`RunSpec`, executed by :func:`run_one` (a pure function of
its spec: same spec, same numbers), and every reference-policy evaluation a :class:`BaselineSpec`
(:func:`run_baseline`), scheduled in the same pool: the slow ones (:data:`SLOW_REFERENCE_POLICIES`)
before the training runs, the others after them. A backend maps them over its workers:
``"local"`` uses a process pool on this machine, ``"ray"`` submits each spec as a Ray task
(see :mod:`evsafe.sweep`). A run that raises is retried once; if it fails again its row is
kept in the results with ``status="failed"`` and the error, never silently dropped.

Behind the voltage safety filter (:mod:`evsafe.safety`, ``ReproduceOptions.safety_filter``, on by
default): every learner run is also evaluated behind the filter (rows ``sacl+filter``, ``sac+filter``,
``ddpg+filter``: the same trained models), and so are ``uncontrolled`` and ``rule_based``
(``uncontrolled+filter``, ``rule_based+filter``); ``filter_cost_aud`` is each filtered row's cost
minus its unfiltered row's. ``filtered_training_seeds`` (default 1) seeds of SACL and SAC are also
trained behind the filter (rows ``sacl+filter (filtered training)``, ...; Fig. 6 compares their
violations during training with the unfiltered runs'). ``vvn_idle_safe`` counts the AC violations on
the test days on which every charger idle is AC-safe (where a filter can be fully safe).

Outputs in ``out_dir``::

    table1.csv / table1.md       one row per policy (sacl, sacl+filter, sac, ..., uncontrolled, uncontrolled+filter,
                                 rule_based, rule_based+filter, mpc, oracle, oracle_unconstrained, the filtered-
                                 training rows); VVN / VVA judged under exact AC, LinDistFlow's beside
    runs.csv                     one row per training run (algo, seed, beta, safety_filter (trained behind it),
                                 run_dir relative to out_dir, test-day metrics, the same behind the filter
                                 (``<metric>_filtered``), status, error; for sacl the resolved cost_limit and
                                 the final_lambda)
    runs/<algo>_seed<k>_beta<b>[_filter]/ each run's folder (model, TensorBoard logs, episodes.csv,
                                 evaluation/ac, evaluation/ac_filter)
    baselines/<policy>[+filter]/ the reference policies' evaluation tables
    fig2_reward_convergence.png, fig3_station_power.png, fig4_vva_histogram.png, fig4_beta_sweep.png,
    fig5_learning_curves.png, fig6_training_violations.png
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import pickle
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from evsafe import atomic
from evsafe.data.scenario_set import DEFAULT_N_DAYS
from evsafe.evaluation import evaluate, make_eval_env
from evsafe.figures import learner_row as learner_label
from evsafe.figures import make_figures
from evsafe.sweep import map_runs
from evsafe.training.builders import build_scenarios, load_model, reference_env_config
from evsafe.training.config import ALGOS, ExperimentConfig, config_from_dict, with_overrides
from evsafe.training.evaluate import evaluate_baseline, evaluate_run
from evsafe.training.run import fill_base_cache, train_or_resume

#: Metric columns of Table I (per policy: the total over the test days): VVN / VVA under exact AC
#: (the judge), the same under LinDistFlow beside them.
TABLE_METRICS: tuple[str, ...] = ("cost_aud", "unfinished_kwh", "vvn", "vva_pu", "vvn_lindistflow", "vva_lindistflow")
#: The reference policies of Table I, in row order (``oracle``: AC-safe; ``oracle_unconstrained``:
#: without voltage limits, the cost floor).
REFERENCE_POLICIES: tuple[str, ...] = ("uncontrolled", "rule_based", "mpc", "oracle", "oracle_unconstrained")
POLICY_ORDER: tuple[str, ...] = (*ALGOS, *REFERENCE_POLICIES)
BETA_SWEEP: tuple[float, ...] = (0.0, 0.5, 1.0)
#: The reference policies also evaluated behind the safety filter (the oracles plan their own limits).
FILTERED_REFERENCE_POLICIES: tuple[str, ...] = ("uncontrolled", "rule_based", "mpc")
#: Default ``residual_base``: the learners are also trained as residuals on the MPC (rows
#: ``<algo> (residual on mpc)``).
RESIDUAL_BASE = "mpc"
#: The algorithms also trained behind the safety filter (``filtered_training_seeds`` seeds each).
FILTERED_TRAINING_ALGOS: tuple[str, ...] = ("sacl", "sac")
#: Default ``filtered_training_seeds``: one filtered training run per algorithm of
#: :data:`FILTERED_TRAINING_ALGOS` (seed 0), enough for Fig. 6 at a sixth of the default sweep's runs.
FILTERED_TRAINING_SEEDS = 1
#: The reference policies drawn as lines in the learning curves (Fig. 5).
FIGURE_REFERENCES: tuple[str, ...] = ("mpc", "oracle")
#: Suffix of a policy's row behind the safety filter.
FILTER_SUFFIX = "+filter"

#: ``--quick``: what changes from the built-in full configuration (``evsafe config`` prints it)
#: so the sweep finishes in minutes on a laptop (same method and rows, smaller budget):
#: 20 training days per run, a 2-day random warm-up, a held-out evaluation every 5 days (Fig. 5), one seed;
#: a residual learner's actor is held for the first 4 days (a fifth of the run, as 40 of the full 200).
#: On the embedded default the scenario set shrinks to 20 days (16 train, of which 3 validation,
#: and 4 test days, against 60 / 12 / 15); with data files only the validation days shrink.
QUICK_OVERRIDES: dict[str, Any] = {
    "train": {"episodes": 20, "eval_every_episodes": 5, "checkpoint_every_episodes": 10,
              "residual_actor_warmup_days": 4},
    "algos": {algo: {"learning_starts": 192} for algo in ALGOS},
    "data": {"n_days": 20, "validation_days": 3},
}
QUICK_SEEDS = 1
FULL_SEEDS = 5


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one): the default ``workers``."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):  # no sched_getaffinity (macOS, Windows)
        return os.cpu_count() or 1


@dataclass(frozen=True)
class ReproduceOptions:
    """Options of ``evsafe reproduce``.

    Attributes:
        quick: use the quick template (a few training episodes per run, minutes on a laptop).
        seeds: seeds per algorithm (default: the template's).
        workers: parallel runs for the local backend (and the CPUs of a local Ray instance);
            default: :func:`available_cores`.
        backend: ``"local"`` or ``"ray"``.
        address: Ray cluster address (``None``: start a local Ray instance).
        episodes: override of the training episodes of every run.
        beta_sweep: also train SACL at beta in {0, 0.5, 1} for Fig. 4.
        data_dir: real-data folder (``None``: embedded default scenarios).
        preset: scenario preset (``None``: the config's, by default ``"stressed_spot"``).
        progress: show a bar of finished sweep runs (training runs and reference-policy evaluations) on stderr (local backend).
        safety_filter: also evaluate every learner run, ``uncontrolled`` and ``rule_based`` behind
            the voltage safety filter (the config's ``safety_filter`` settings) for the ``+filter`` rows.
        filtered_training_seeds: seeds of SACL and SAC also trained behind the filter (``None``:
            :data:`FILTERED_TRAINING_SEEDS`; 0: none, then Fig. 6 is not drawn).
        residual_base: also train every algorithm (the template's seeds) as a residual learner on
            this reference policy (``train.base``; default :data:`RESIDUAL_BASE`), rows
            ``<algo> (residual on <base>)``; ``"none"``: no residual runs. Their shadow base's
            actions are kept in ``out_dir/base_cache`` and shared by the runs.
    """
    quick: bool = False
    seeds: int | None = None
    workers: int = field(default_factory=available_cores)
    backend: str = "local"
    address: str | None = None
    episodes: int | None = None
    beta_sweep: bool = True
    data_dir: str | None = None
    preset: str | None = None
    progress: bool = False
    safety_filter: bool = True
    filtered_training_seeds: int | None = None
    residual_base: str = RESIDUAL_BASE


@dataclass(frozen=True)
class RunSpec:
    """One training run of the sweep (picklable, sent to workers as plain data).

    ``safety_filter``: trained (and evaluated) behind the voltage safety filter;
    ``evaluate_filtered``: an unfiltered run is also evaluated behind it (the ``+filter`` rows)."""

    algo: str
    seed: int
    beta: float
    config: dict[str, Any] = field(compare=False)
    run_dir: str = field(compare=False, default="")
    safety_filter: bool = False
    evaluate_filtered: bool = field(compare=False, default=False)
    base: str = "none"

    @property
    def name(self) -> str:
        return run_name(self.algo, self.seed, self.beta, self.safety_filter, self.base)


def run_name(algo: str, seed: int, beta: float, safety_filter: bool = False, base: str = "none") -> str:
    """Folder name of a training run of the sweep, e.g. ``sacl_seed0_beta0.5`` (``..._filter``
    when trained behind the safety filter, ``..._residual_mpc`` for a residual learner on the MPC)."""
    return (f"{algo}_seed{seed}_beta{beta:g}" + ("_filter" if safety_filter else "")
            + ("" if base == "none" else f"_residual_{base}"))


def sweep_specs(base: ExperimentConfig, n_seeds: int, beta_sweep: bool, out_dir: Path,
                filtered_training_seeds: int = 0, evaluate_filtered: bool = False,
                residual_base: str = "none") -> list[RunSpec]:
    """Training runs of the sweep, in a fixed order: algos x seeds at the base beta, then the beta
    sweep, then :data:`FILTERED_TRAINING_ALGOS` x ``filtered_training_seeds`` behind the filter,
    then (``residual_base`` other than ``"none"``) algos x seeds as residual learners on that base."""
    base_beta = float(base.env.beta)
    wanted: list[tuple[str, int, float, bool, str]] = [(a, s, base_beta, False, "none") for a in ALGOS
                                                       for s in range(n_seeds)]
    if beta_sweep:
        wanted += [("sacl", 0, b, False, "none") for b in BETA_SWEEP if not math.isclose(b, base_beta)]
    wanted += [(a, s, base_beta, True, "none") for a in FILTERED_TRAINING_ALGOS for s in range(filtered_training_seeds)]
    if residual_base != "none":
        wanted += [(a, s, base_beta, False, residual_base) for a in ALGOS for s in range(n_seeds)]
    specs = []
    for algo, seed, beta, filtered, res_base in wanted:
        name = run_name(algo, seed, beta, filtered, res_base)
        train = {} if res_base == "none" else {"base": res_base, "base_cache_dir": str((out_dir / "base_cache").resolve())}
        raw = with_overrides(base, algo=algo, seed=seed, beta=beta, source=name,
                             safety_filter={"enabled": filtered}, train=train).to_dict()
        run_dir = (out_dir / "runs" / name).resolve()
        specs.append(RunSpec(algo, seed, beta, raw, str(run_dir), safety_filter=filtered,
                             evaluate_filtered=evaluate_filtered and not filtered, base=res_base))
    return specs


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Train one run (resuming it if its folder holds an unfinished run) and evaluate it on the test days.

    Returns a plain dict: the spec's identity, the totals over test days of every metric of
    :func:`evsafe.evaluate` (behind the filter for a run trained behind it), the same behind the
    filter as ``<metric>_filtered`` when ``spec.evaluate_filtered``, and ``status="ok"``.
    """
    torch.set_num_threads(1)
    config = config_from_dict(spec.config, source=f"run {spec.name}")
    run_dir = train_or_resume(config, spec.run_dir)  # an interrupted sweep picks up where each run stopped
    result, _ = evaluate_run(run_dir, out_dir=run_dir / "evaluation", record_steps=True)
    totals = result.totals
    row = {"algo": spec.algo, "seed": spec.seed, "beta": spec.beta, "safety_filter": spec.safety_filter,
           "base": spec.base, "run_dir": spec.run_dir, "status": "ok", "error": "",
           **{k: float(v) for k, v in totals.items()}}
    if spec.evaluate_filtered:
        filtered, _ = evaluate_run(run_dir, out_dir=run_dir / "evaluation_filter", safety_filter=True)
        row.update({f"{k}_filtered": float(v) for k, v in filtered.totals.items()})
    if spec.algo == "sacl":  # the resolved budget d (cost per day) and the final multiplier


        row["cost_limit"] = float(json.loads((run_dir / "run.json").read_text()).get("cost_limit", float("nan")))
        row["final_lambda"] = float(load_model(run_dir).lagrange_multiplier)
    return row


@dataclass(frozen=True)
class BaselineSpec:
    """One reference-policy evaluation of the sweep (picklable): run in the same worker pool as the
    training runs, so the reference policies (the MPC re-solves an LP at every step) overlap them
    instead of following them."""

    name: str
    config: dict[str, Any] = field(compare=False)
    out_dir: str = field(compare=False, default="")
    safety_filter: bool = False

    @property
    def label(self) -> str:
        """The policy's row in Table I: ``name`` or ``name+filter``."""
        return self.name + (FILTER_SUFFIX if self.safety_filter else "")


@dataclass(frozen=True)
class BaseCacheSpec:
    """One shard of the residual runs' shadow base (picklable): plays ``train.base`` of ``config`` on
    every ``n_shards``-th day a residual run reads, from day ``shard`` on, into ``train.base_cache_dir``
    (:func:`evsafe.training.run.fill_base_cache`). The sweep schedules one shard per worker before
    the training runs, so the base plays each day once instead of once per residual run."""

    config: dict[str, Any] = field(compare=False)
    shard: int = 0
    n_shards: int = 1


def base_cache_specs(specs: list[RunSpec], n_shards: int) -> list[BaseCacheSpec]:
    """``n_shards`` shards filling the shadow base cache of the residual runs among ``specs``
    (none without a residual run in ``"shadow"`` base mode). The residual runs of a sweep share one base and one cache, so
    the first one's config stands for all."""
    residual = [spec for spec in specs if spec.base != "none" and spec.config["train"]["base_mode"] == "shadow"
                and spec.config["train"].get("base_route", "correction") == "correction"]
    if not residual:
        return []
    return [BaseCacheSpec(residual[0].config, shard, n_shards) for shard in range(n_shards)]


#: The reference policies that take longest (LP solves per day or per step): scheduled before the
#: training runs so that they finish while the runs train; the others follow the runs.
SLOW_REFERENCE_POLICIES: tuple[str, ...] = ("mpc", "oracle", "oracle_unconstrained")


def baseline_specs(base: ExperimentConfig, out_dir: Path, safety_filter: bool) -> list[BaselineSpec]:
    """The reference-policy evaluations of Table I: every policy of :data:`REFERENCE_POLICIES`, and
    those of :data:`FILTERED_REFERENCE_POLICIES` also behind the filter when ``safety_filter``."""
    raw = base.to_dict()
    specs = []
    for name in REFERENCE_POLICIES:
        specs.append(BaselineSpec(name, raw, str((out_dir / "baselines" / name).resolve())))
        if safety_filter and name in FILTERED_REFERENCE_POLICIES:
            specs.append(BaselineSpec(name, raw, str((out_dir / "baselines" / (name + FILTER_SUFFIX)).resolve()),
                                      safety_filter=True))
    return specs


def run_baseline(spec: BaselineSpec) -> dict[str, Any]:
    """Evaluate one reference policy on the test days (writing its tables into ``spec.out_dir``);
    returns ``{"label", "totals" (Series), "days" (DataFrame)}``. An error is raised, not retried:
    a reference policy is deterministic, so a second try would fail the same way."""
    config = config_from_dict(spec.config, source=f"reference policy {spec.label}")
    result = evaluate_baseline(spec.name, config, out_dir=spec.out_dir, safety_filter=spec.safety_filter)
    return {"label": spec.label, "totals": result.totals, "days": result.days}


#: The file a finished sweep task leaves in its folder (the run folder, or the reference policy's
#: tables folder): the task's digest and its result, so that a sweep started again with the same
#: ``--out`` reuses it instead of training or evaluating again (:func:`_run_task`).
SWEEP_RESULT = "sweep_result.pkl"


def _task_digest(spec: RunSpec | BaselineSpec) -> str:
    """A digest of everything that determines a task's result (its whole spec, config included)."""
    return hashlib.sha256(json.dumps(dataclasses.asdict(spec), sort_keys=True, default=str).encode()).hexdigest()


def _task_folder(spec: RunSpec | BaselineSpec) -> Path:
    return Path(spec.out_dir if isinstance(spec, BaselineSpec) else spec.run_dir)


def _run_task(spec: RunSpec | BaselineSpec | BaseCacheSpec) -> dict[str, Any]:
    """What the sweep's workers run: a reference-policy evaluation, a shard of the shadow base
    cache, or a training run.

    A task whose folder holds a :data:`SWEEP_RESULT` with the same digest (a finished task of an
    earlier, interrupted sweep with the same settings) returns that result unchanged; a finished
    task writes it (atomically) for the next time. Failed runs are not stored: they run again.
    """
    if isinstance(spec, BaseCacheSpec):  # its result is the cache itself, which it skips where filled
        torch.set_num_threads(1)
        config = config_from_dict(spec.config, source="shadow base cache")
        return {"days": fill_base_cache(config, shard=spec.shard, n_shards=spec.n_shards)}
    path = _task_folder(spec) / SWEEP_RESULT
    digest = _task_digest(spec)
    if path.exists():
        try:
            with path.open("rb") as f:
                stored = pickle.load(f)
            if stored.get("digest") == digest:
                return stored["result"]
        except (pickle.UnpicklingError, EOFError, AttributeError, KeyError, TypeError):
            pass  # damaged or from another version: the task runs again
    result = run_baseline(spec) if isinstance(spec, BaselineSpec) else run_with_retry(spec)
    if result.get("status", "ok") == "ok":
        atomic.write_with(path, lambda tmp: tmp.write_bytes(pickle.dumps({"digest": digest, "result": result})))
    return result


def run_with_retry(spec: RunSpec) -> dict[str, Any]:
    """:func:`run_one`, retried once; a second failure becomes a ``status="failed"`` row."""
    error = ""
    for _attempt in range(2):
        try:
            return run_one(spec)
        except Exception as err:  # noqa: BLE001 - reported in the results, never swallowed
            error = f"{type(err).__name__}: {err}"
    return {"algo": spec.algo, "seed": spec.seed, "beta": spec.beta, "safety_filter": spec.safety_filter,
            "base": spec.base, "run_dir": spec.run_dir, "status": "failed", "error": error}


def quick_config(base: ExperimentConfig | None = None) -> ExperimentConfig:
    """``base`` (default: the built-in full configuration) with :data:`QUICK_OVERRIDES` applied."""
    base = base or ExperimentConfig()
    # the quick set is never larger than the base's (a tiny test config stays tiny)
    data = {"validation_days": min(QUICK_OVERRIDES["data"]["validation_days"], base.data.validation_days)}
    if all(path is None for path in base.data.resolved_files().values()):  # data.n_days sizes the embedded default only
        data["n_days"] = min(QUICK_OVERRIDES["data"]["n_days"], base.data.n_days or DEFAULT_N_DAYS)
    return with_overrides(base, algo_params=QUICK_OVERRIDES["algos"], train=QUICK_OVERRIDES["train"],
                          data=data, source="quick settings")


def reproduce(options: ReproduceOptions, out_dir: str | Path = "results",
              base_config: ExperimentConfig | None = None) -> str:
    """Run the sweep, write the tables and figures, and return Table I as markdown."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    base = with_overrides(base_config or ExperimentConfig(), data_dir=options.data_dir, preset=options.preset,
                          source="reproduce options")
    if options.quick:
        base = quick_config(base)  # after data_dir: with data files the quick set keeps their days
    base = with_overrides(base, episodes=options.episodes, source="reproduce options")
    n_seeds = options.seeds if options.seeds is not None else _template_seeds(options.quick)
    if n_seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {n_seeds}")
    n_filtered = FILTERED_TRAINING_SEEDS if options.filtered_training_seeds is None else options.filtered_training_seeds
    if n_filtered < 0:
        raise ValueError(f"--filtered-training-seeds must be >= 0, got {n_filtered}")
    specs = sweep_specs(base, n_seeds, options.beta_sweep, out_dir, filtered_training_seeds=n_filtered,
                        evaluate_filtered=options.safety_filter, residual_base=options.residual_base)
    references = baseline_specs(base, out_dir, options.safety_filter)
    slow = [r for r in references if r.name in SLOW_REFERENCE_POLICIES]
    cache_shards = base_cache_specs(specs, n_shards=max(int(options.workers), 1))
    tasks = [*slow, *cache_shards, *specs, *(r for r in references if r.name not in SLOW_REFERENCE_POLICIES)]
    results = map_runs(_run_task, tasks, backend=options.backend, workers=options.workers,
                       address=options.address, progress=options.progress)
    rows = [row for task, row in zip(tasks, results, strict=True) if isinstance(task, RunSpec)]
    runs = pd.DataFrame(rows)
    runs["run_dir"] = [str(Path(d).relative_to(out_dir.resolve())) for d in runs["run_dir"]]
    atomic.write_with(out_dir / "runs.csv", lambda tmp: runs.to_csv(tmp, index=False))  # again below, with the idle-safe VVN

    by_label = {row["label"]: row for task, row in zip(tasks, results, strict=True) if isinstance(task, BaselineSpec)}
    baselines = {r.label: by_label[r.label]["totals"] for r in references}  # Table I's row order
    days = {r.label: by_label[r.label]["days"] for r in references}
    idle_safe = idle_safe_days(base)
    for name, frame in days.items():
        baselines[name] = pd.concat([baselines[name], pd.Series({"vvn_idle_safe": idle_safe_vvn(frame, idle_safe)})])
    runs = with_idle_safe_vvn(runs, out_dir, idle_safe)
    atomic.write_with(out_dir / "runs.csv", lambda tmp: runs.to_csv(tmp, index=False))
    base_beta = float(base.env.beta)
    table = table1(runs, baselines, base_beta)
    atomic.write_with(out_dir / "table1.csv", lambda tmp: table.to_csv(tmp, index=False, float_format="%.6g"))
    markdown = table1_markdown(table)
    atomic.write_text(out_dir / "table1.md", markdown + "\n")


    # the MPC (the residual learners' base and start) and the AC-safe oracle (the bound) as lines
    references = {name: baselines[name] for name in FIGURE_REFERENCES}
    for figure, status in make_figures(out_dir, runs, base, references=references).items():
        if status != "written":
            warnings.warn(f"{figure} not drawn: {status} (see runs.csv)", stacklevel=2)
    return markdown


def _template_seeds(quick: bool) -> int:
    return QUICK_SEEDS if quick else FULL_SEEDS


def idle_safe_days(config: ExperimentConfig) -> np.ndarray:
    """Positions of the test days of ``config`` on which every charger idle (base load and PV
    alone) has no AC violation: the days on which a safety filter can be fully safe."""
    env = make_eval_env(build_scenarios(config, carve=False), config=reference_env_config(config))
    zeros = np.zeros(env.action_space.shape)
    days = evaluate(lambda obs: zeros, env=env).days
    return days.index[days["vvn"] == 0].to_numpy()


def idle_safe_vvn(days: pd.DataFrame, idle_safe: np.ndarray) -> float:
    """AC VVN of a policy's day rows (index: test-day position) summed over the idle-safe days."""
    return float(days.loc[days.index.isin(idle_safe), "vvn"].sum())


def with_idle_safe_vvn(runs: pd.DataFrame, out_dir: Path, idle_safe: np.ndarray) -> pd.DataFrame:
    """``runs`` with ``vvn_idle_safe`` (and ``vvn_idle_safe_filtered``) read from each finished run's
    ``evaluation/days.csv`` (``evaluation_filter/days.csv``); run folders relative to ``out_dir``."""
    runs = runs.copy()
    for column, folder in (("vvn_idle_safe", "evaluation"), ("vvn_idle_safe_filtered", "evaluation_filter")):
        values = []
        for run_dir, status in zip(runs["run_dir"], runs["status"], strict=True):
            path = Path(out_dir) / run_dir / folder / "days.csv"
            ok = status == "ok" and path.exists()
            values.append(idle_safe_vvn(pd.read_csv(path, index_col="day_index"), idle_safe) if ok else float("nan"))
        runs[column] = values
    return runs


#: Columns of Table I beyond :data:`TABLE_METRICS`: VVN on the idle-safe test days, and a filtered
#: row's cost minus its unfiltered row's (AUD).
EXTRA_COLUMNS: tuple[str, ...] = ("vvn_idle_safe", "filter_cost_aud")


def _learner_row(name: str, ok: pd.DataFrame, n_failed: int, suffix: str = "") -> dict[str, Any]:
    row: dict[str, Any] = {"policy": name}
    for m in (*TABLE_METRICS, "vvn_idle_safe"):
        column = m + suffix
        values = ok[column].to_numpy(dtype=float) if len(ok) and column in ok else np.array([])
        values = values[np.isfinite(values)]
        row[m] = float(values.mean()) if values.size else float("nan")
        row[f"{m}_std"] = float(values.std(ddof=1)) if values.size > 1 else 0.0 if values.size else float("nan")
    row["seeds"] = int(len(ok))
    row["failed"] = int(n_failed)
    return row


def table1(runs: pd.DataFrame, baselines: dict[str, pd.Series], beta: float) -> pd.DataFrame:
    """One row per policy: metrics (mean over seeds of test-day totals), their std, seeds, oracle gaps.

    ``baselines``: totals of the reference policies by name; must hold ``oracle`` and
    ``oracle_unconstrained``; rows follow :data:`REFERENCE_POLICIES` for those present, each
    followed by its ``+filter`` row where ``baselines`` has one. Learner rows: each algorithm, its
    runs behind the filter (``<algo>+filter``, from the ``<metric>_filtered`` columns) where
    present, and after the reference rows the runs trained behind the filter
    (``<algo>+filter (filtered training)``). ``oracle_gap`` = policy cost - oracle cost (AUD, the
    AC-safe oracle); ``floor_gap`` = policy cost - cost of the oracle without voltage limits (AUD);
    ``filter_cost_aud`` = a filtered row's cost - its unfiltered row's (AUD; the filtered-training
    rows against the algorithm's unfiltered row); ``vvn_idle_safe``: VVN on the test days on which
    idle chargers are AC-safe (NaN where not known). Failed runs are counted in ``failed`` and left
    out of the means.
    """
    oracle_cost = float(baselines["oracle"]["cost_aud"])
    floor_cost = float(baselines["oracle_unconstrained"]["cost_aud"])
    if len(runs) and "safety_filter" not in runs:
        runs = runs.assign(safety_filter=False)
    if len(runs) and "base" not in runs:
        runs = runs.assign(base="none")
    rows, late = [], []
    trained_filtered = runs["safety_filter"].fillna(False).astype(bool) if len(runs) else None
    residual_bases = sorted({b for b in runs["base"].fillna("none") if b != "none"}) if len(runs) else []
    for algo, res_base in [(a, "none") for a in ALGOS] + [(a, b) for b in residual_bases for a in ALGOS]:
        of_base = (runs["base"].fillna("none") == res_base) if len(runs) else None
        at_beta = (runs["algo"] == algo) & np.isclose(runs["beta"], beta) & of_base if len(runs) else None
        mine = runs[at_beta & ~trained_filtered] if len(runs) else runs
        if res_base != "none" and not len(mine):
            continue
        ok = mine[mine["status"] == "ok"] if len(mine) else mine
        label = learner_label(algo, res_base)
        base_row = _learner_row(label, ok, len(mine) - len(ok))
        rows.append(base_row)
        if len(mine) and "cost_aud_filtered" in mine:
            row = _learner_row(label + FILTER_SUFFIX, ok, len(mine) - len(ok), suffix="_filtered")
            row["filter_cost_aud"] = row["cost_aud"] - base_row["cost_aud"]
            rows.append(row)
        if len(runs) and (at_beta & trained_filtered).any():
            mine_f = runs[at_beta & trained_filtered]
            ok_f = mine_f[mine_f["status"] == "ok"]
            row = _learner_row(f"{algo}{FILTER_SUFFIX} (filtered training)", ok_f, len(mine_f) - len(ok_f))
            row["filter_cost_aud"] = row["cost_aud"] - base_row["cost_aud"]
            late.append(row)
    for name in (n for n in REFERENCE_POLICIES if n in baselines):
        for key in (name, name + FILTER_SUFFIX):
            if key not in baselines:
                continue
            totals = baselines[key]
            row = {"policy": key}
            for m in (*TABLE_METRICS, "vvn_idle_safe"):
                row[m] = float(totals[m]) if m in totals else float("nan")
                row[f"{m}_std"] = 0.0
            row["seeds"], row["failed"] = 1, 0
            if key != name:
                row["filter_cost_aud"] = row["cost_aud"] - float(baselines[name]["cost_aud"])
            rows.append(row)
    table = pd.DataFrame(rows + late)
    if "filter_cost_aud" not in table:
        table["filter_cost_aud"] = float("nan")
    table["oracle_gap"] = table["cost_aud"] - oracle_cost
    table["floor_gap"] = table["cost_aud"] - floor_cost
    cols = ["policy", *[c for m in TABLE_METRICS for c in (m, f"{m}_std")], "vvn_idle_safe", "vvn_idle_safe_std",
            "filter_cost_aud", "seeds", "failed", "oracle_gap", "floor_gap"]
    return table[cols]


def table1_markdown(table: pd.DataFrame) -> str:
    """Table I layout: Cost ($), UD (kWh), VVN, VVA (p.u.) as mean ± std, the gap to the oracle, VVN
    on the idle-safe days and the filter's cost penalty."""
    lines = [
        "| Policy | Cost (AUD) | UD (kWh) | VVN (AC) | VVA (AC, p.u.) | VVN (LinDistFlow) | VVA (LinDistFlow, p.u.) "
        "| VVN on idle-safe days (AC) | Filter cost (AUD) | Gap to oracle (AUD) | Gap to floor (AUD) | Seeds |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in table.iterrows():
        cells = []
        for m, fmt in zip((*TABLE_METRICS, "vvn_idle_safe"), ("{:.1f}", "{:.1f}", "{:.0f}", "{:.3f}", "{:.0f}", "{:.3f}",
                                                               "{:.0f}"), strict=True):
            value = r[m]
            cell = "" if not np.isfinite(value) else fmt.format(value)
            if r["seeds"] > 1 and np.isfinite(value):
                cell += " ± " + fmt.format(r[f"{m}_std"])
            cells.append(cell)
        penalty = "" if not np.isfinite(r["filter_cost_aud"]) else f"{r['filter_cost_aud']:+.1f}"
        seeds = f"{int(r['seeds'])}" + (f" ({int(r['failed'])} failed)" if r["failed"] else "")
        lines.append(f"| {r['policy']} | " + " | ".join(cells)
                     + f" | {penalty} | {r['oracle_gap']:.1f} | {r['floor_gap']:.1f} | {seeds} |")
    return "\n".join(lines)


__all__ = ["ReproduceOptions", "RunSpec", "idle_safe_days", "learner_label", "reproduce", "run_one", "sweep_specs", "table1",
           "table1_markdown"]
