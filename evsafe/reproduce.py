"""The Table I sweep: SACL, SAC and DDPG over several seeds plus the three reference
policies, all evaluated on the same test days, with the paper's figures.

Every training run is a :class:`RunSpec`, executed by :func:`run_one` (a pure function of
its spec: same spec, same numbers). A backend maps :func:`run_one` over the specs:
``"local"`` uses a process pool on this machine, ``"ray"`` submits each spec as a Ray task
(see :mod:`evsafe.sweep`). A run that raises is retried once; if it fails again its row is
kept in the results with ``status="failed"`` and the error, never silently dropped.

Outputs in ``out_dir``::

    table1.csv / table1.md       one row per policy (sacl, sac, ddpg, uncontrolled, rule_based, mpc, oracle,
                                 oracle_unconstrained); VVN / VVA judged under exact AC, LinDistFlow's beside
    runs.csv                     one row per training run (algo, seed, beta, run_dir relative to
                                 out_dir, test-day metrics, status, error; for sacl the resolved
                                 cost_limit and the final_lambda)
    runs/<algo>_seed<k>_beta<b>/ each run's folder (model, TensorBoard logs, episodes.csv, evaluation)
    baselines/<policy>/          the reference policies' evaluation tables
    fig2_reward_convergence.png, fig3_station_power.png, fig4_vva_histogram.png, fig4_beta_sweep.png,
    fig5_learning_curves.png
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from evsafe.training.config import ALGOS, ExperimentConfig, config_from_dict, with_overrides

#: Metric columns of Table I (per policy: the total over the test days): VVN / VVA under exact AC
#: (the judge), the same under LinDistFlow beside them.
TABLE_METRICS: tuple[str, ...] = ("cost_aud", "unfinished_kwh", "vvn", "vva_pu", "vvn_lindistflow", "vva_lindistflow")
#: The reference policies of Table I, in row order (``oracle``: AC-safe; ``oracle_unconstrained``:
#: without voltage limits, the cost floor).
REFERENCE_POLICIES: tuple[str, ...] = ("uncontrolled", "rule_based", "mpc", "oracle", "oracle_unconstrained")
POLICY_ORDER: tuple[str, ...] = (*ALGOS, *REFERENCE_POLICIES)
BETA_SWEEP: tuple[float, ...] = (0.0, 0.5, 1.0)

#: ``--quick``: what changes from the built-in full configuration (experiments/table1.yaml)
#: so the sweep finishes in minutes on a laptop (same method, smaller budget):
#: 20 training days per run, a 2-day random warm-up, a held-out evaluation every 5 days (Fig. 5), one seed.
QUICK_OVERRIDES: dict[str, Any] = {
    "train": {"episodes": 20, "eval_every_episodes": 5, "checkpoint_every_episodes": 10},
    "algos": {algo: {"learning_starts": 192} for algo in ALGOS},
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
        preset: scenario preset (``None``: the config's, by default ``"stressed"``).
        progress: show a bar of finished training runs on stderr (local backend).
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


@dataclass(frozen=True)
class RunSpec:
    """One training run of the sweep (picklable, sent to workers as plain data)."""

    algo: str
    seed: int
    beta: float
    config: dict[str, Any] = field(compare=False)
    run_dir: str = field(compare=False, default="")

    @property
    def name(self) -> str:
        return run_name(self.algo, self.seed, self.beta)


def run_name(algo: str, seed: int, beta: float) -> str:
    """Folder name of a training run of the sweep, e.g. ``sacl_seed0_beta0.5``."""
    return f"{algo}_seed{seed}_beta{beta:g}"


def sweep_specs(base: ExperimentConfig, n_seeds: int, beta_sweep: bool, out_dir: Path) -> list[RunSpec]:
    """Training runs of the sweep, in a fixed order: algos x seeds at the base beta, then the beta sweep."""
    base_beta = float(base.env.beta)
    wanted: list[tuple[str, int, float]] = [(a, s, base_beta) for a in ALGOS for s in range(n_seeds)]
    if beta_sweep:
        wanted += [("sacl", 0, b) for b in BETA_SWEEP if not math.isclose(b, base_beta)]
    specs = []
    for algo, seed, beta in wanted:
        raw = with_overrides(base, algo=algo, seed=seed, beta=beta, source=run_name(algo, seed, beta)).to_dict()
        run_dir = (out_dir / "runs" / run_name(algo, seed, beta)).resolve()
        specs.append(RunSpec(algo, seed, beta, raw, str(run_dir)))
    return specs


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Train one run (resuming it if its folder holds an unfinished run) and evaluate it on the test days.

    Returns a plain dict: the spec's identity, the totals over test days of every metric of
    :func:`evsafe.evaluate`, and ``status="ok"``.
    """
    import torch

    from evsafe.evaluation import evaluate_run
    from evsafe.training.run import train_or_resume

    torch.set_num_threads(1)
    config = config_from_dict(spec.config, source=f"run {spec.name}")
    run_dir = train_or_resume(config, spec.run_dir)  # an interrupted sweep picks up where each run stopped
    result, _ = evaluate_run(run_dir, out_dir=run_dir / "evaluation", record_steps=True)
    totals = result.totals
    row = {"algo": spec.algo, "seed": spec.seed, "beta": spec.beta, "run_dir": spec.run_dir,
           "status": "ok", "error": "", **{k: float(v) for k, v in totals.items()}}
    if spec.algo == "sacl":  # the resolved budget d (cost per day) and the final multiplier
        import json

        from evsafe.training.builders import load_model

        row["cost_limit"] = float(json.loads((run_dir / "run.json").read_text()).get("cost_limit", float("nan")))
        row["final_lambda"] = float(load_model(run_dir).lagrange_multiplier)
    return row


def _run_with_retry(spec: RunSpec) -> dict[str, Any]:
    """:func:`run_one`, retried once; a second failure becomes a ``status="failed"`` row."""
    error = ""
    for _attempt in range(2):
        try:
            return run_one(spec)
        except Exception as err:  # noqa: BLE001 - reported in the results, never swallowed
            error = f"{type(err).__name__}: {err}"
    return {"algo": spec.algo, "seed": spec.seed, "beta": spec.beta, "run_dir": spec.run_dir,
            "status": "failed", "error": error}


def quick_config(base: ExperimentConfig | None = None) -> ExperimentConfig:
    """``base`` (default: the built-in full configuration) with :data:`QUICK_OVERRIDES` applied."""
    return with_overrides(base or ExperimentConfig(), algo_params=QUICK_OVERRIDES["algos"],
                          train=QUICK_OVERRIDES["train"], source="quick settings")


def reproduce(options: ReproduceOptions, out_dir: str | Path = "results",
              base_config: ExperimentConfig | None = None) -> str:
    """Run the sweep, write the tables and figures, and return Table I as markdown."""
    from evsafe.sweep import map_runs

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    base = base_config or ExperimentConfig()
    if options.quick:
        base = quick_config(base)
    base = with_overrides(base, episodes=options.episodes, data_dir=options.data_dir, preset=options.preset,
                          source="reproduce options")
    n_seeds = options.seeds if options.seeds is not None else _template_seeds(options.quick)
    if n_seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {n_seeds}")
    specs = sweep_specs(base, n_seeds, options.beta_sweep, out_dir)
    rows = map_runs(_run_with_retry, specs, backend=options.backend, workers=options.workers,
                    address=options.address, progress=options.progress)
    runs = pd.DataFrame(rows)
    runs["run_dir"] = [str(Path(d).relative_to(out_dir.resolve())) for d in runs["run_dir"]]
    runs.to_csv(out_dir / "runs.csv", index=False)

    from evsafe.evaluation import evaluate_baseline

    baselines = {}
    for name in REFERENCE_POLICIES:
        baselines[name] = evaluate_baseline(name, base, out_dir=out_dir / "baselines" / name,
                                            progress=options.progress).totals
    base_beta = float(base.env.beta)
    table = table1(runs, baselines, base_beta)
    table.to_csv(out_dir / "table1.csv", index=False, float_format="%.6g")
    markdown = table1_markdown(table)
    (out_dir / "table1.md").write_text(markdown + "\n")

    from evsafe.figures import make_figures

    references = {name: baselines[name] for name in ("rule_based", "oracle")}
    for figure, status in make_figures(out_dir, runs, base, references=references).items():
        if status != "written":
            warnings.warn(f"{figure} not drawn: {status} (see runs.csv)", stacklevel=2)
    return markdown


def _template_seeds(quick: bool) -> int:
    return QUICK_SEEDS if quick else FULL_SEEDS


def table1(runs: pd.DataFrame, baselines: dict[str, pd.Series], beta: float) -> pd.DataFrame:
    """One row per policy: metrics (mean over seeds of test-day totals), their std, seeds, oracle gaps.

    ``baselines``: totals of the reference policies by name; must hold ``oracle`` and
    ``oracle_unconstrained``; rows follow :data:`REFERENCE_POLICIES` for those present.
    ``oracle_gap`` = policy cost - oracle cost (AUD, the AC-safe oracle); ``floor_gap`` = policy
    cost - cost of the oracle without voltage limits (AUD). Failed runs are counted in
    ``failed`` and left out of the means.
    """
    oracle_cost = float(baselines["oracle"]["cost_aud"])
    floor_cost = float(baselines["oracle_unconstrained"]["cost_aud"])
    rows = []
    for algo in ALGOS:
        mine = runs[(runs["algo"] == algo) & np.isclose(runs["beta"], beta)] if len(runs) else runs
        ok = mine[mine["status"] == "ok"] if len(mine) else mine
        row: dict[str, Any] = {"policy": algo}
        for m in TABLE_METRICS:
            values = ok[m].to_numpy(dtype=float) if len(ok) else np.array([])
            row[m] = float(values.mean()) if values.size else float("nan")
            row[f"{m}_std"] = float(values.std(ddof=1)) if values.size > 1 else 0.0 if values.size else float("nan")
        row["seeds"] = int(len(ok))
        row["failed"] = int(len(mine) - len(ok))
        rows.append(row)
    for name in (n for n in REFERENCE_POLICIES if n in baselines):
        row = {"policy": name}
        for m in TABLE_METRICS:
            row[m] = float(baselines[name][m])
            row[f"{m}_std"] = 0.0
        row["seeds"] = 1
        row["failed"] = 0
        rows.append(row)
    table = pd.DataFrame(rows)
    table["oracle_gap"] = table["cost_aud"] - oracle_cost
    table["floor_gap"] = table["cost_aud"] - floor_cost
    cols = ["policy", *[c for m in TABLE_METRICS for c in (m, f"{m}_std")], "seeds", "failed", "oracle_gap", "floor_gap"]
    return table[cols]


def table1_markdown(table: pd.DataFrame) -> str:
    """Table I layout: Cost ($), UD (kWh), VVN, VVA (p.u.) as mean ± std, and the gap to the oracle."""
    lines = [
        "| Policy | Cost (AUD) | UD (kWh) | VVN (AC) | VVA (AC, p.u.) | VVN (LinDistFlow) | VVA (LinDistFlow, p.u.) "
        "| Gap to oracle (AUD) | Gap to floor (AUD) | Seeds |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in table.iterrows():
        cells = []
        for m, fmt in zip(TABLE_METRICS, ("{:.1f}", "{:.1f}", "{:.0f}", "{:.3f}", "{:.0f}", "{:.3f}"), strict=True):
            cell = fmt.format(r[m])
            if r["seeds"] > 1:
                cell += " ± " + fmt.format(r[f"{m}_std"])
            cells.append(cell)
        seeds = f"{int(r['seeds'])}" + (f" ({int(r['failed'])} failed)" if r["failed"] else "")
        lines.append(f"| {r['policy']} | " + " | ".join(cells)
                     + f" | {r['oracle_gap']:.1f} | {r['floor_gap']:.1f} | {seeds} |")
    return "\n".join(lines)


__all__ = ["ReproduceOptions", "RunSpec", "reproduce", "run_one", "sweep_specs", "table1", "table1_markdown"]
