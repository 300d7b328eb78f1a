"""The paper's figures from a results folder written by :func:`evsafe.reproduce.reproduce`.

* ``fig2_reward_convergence.png`` (paper Fig. 2): training-episode reward (AUD, the env's
  reward before any cost penalty) per algorithm, mean and min-max band over seeds, smoothed
  with a moving average of ``smooth`` episodes.
* ``fig3_station_power.png`` (paper Fig. 3): net power of one charging station over a test
  day under SACL (kW; positive = import), with its PV (kW) and the buy / sell prices (AUD/kWh).
* ``fig5_learning_curves.png`` (not in the paper): held-out-day cost (AUD) and VVN against
  training day per algorithm, mean and ± one std band over seeds (each run's
  ``learning_curve.csv``), with the reference policies (rule_based, oracle, ...) as lines.
* ``fig6_training_violations.png`` (not in the paper): AC voltage violations per training day
  (bus-steps, ``episodes.csv``'s ``vvn``, under the run's training voltage model) of the SACL / SAC
  runs trained behind the voltage safety filter next to the unfiltered runs of the same seeds.
* ``fig4_vva_histogram.png`` (paper Fig. 4): histogram of the voltage-violation amounts
  (``max(0, v - V_upper) + max(0, V_lower - v)`` of each violating bus-step, p.u.) on the
  test days for SACL trained with beta in {0, 0.5, 1}; ``fig4_beta_sweep.png``: SACL's test-day
  VVN and VVA (exact AC) against beta, with the final Lagrange multiplier of each beta.

Every figure reads only files of the results folder (``runs.csv``, whose ``run_dir`` column is
relative to that folder, each run's ``episodes.csv`` and ``evaluation/steps.csv`` /
``voltages.npy``), so the folder can be moved and the notebook
``notebooks/compare.ipynb`` can redraw them from a finished sweep.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from evsafe import atomic  # noqa: E402
from evsafe.training.builders import env_config

ALGO_LABELS = {"sacl": "SACL", "sac": "SAC (penalty)", "ddpg": "DDPG (penalty)"}


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1 or len(x) < 2:
        return x
    n = min(n, len(x))
    c = np.cumsum(np.insert(x, 0, 0.0))
    head = c[1:n] / np.arange(1, n)
    return np.concatenate([head, (c[n:] - c[:-n]) / n])


def plain_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """The runs of ``runs`` not trained behind the safety filter (all of them when ``runs.csv``
    predates the ``safety_filter`` column)."""
    if not len(runs) or "safety_filter" not in runs:
        return runs
    return runs[~runs["safety_filter"].fillna(False).astype(bool)]


def convergence_curves(runs: pd.DataFrame, beta: float, root: Path) -> dict[str, np.ndarray]:
    """Per algorithm: episode rewards, shape ``(n_seeds, n_episodes)`` (runs at ``beta`` that finished,
    not trained behind the safety filter).

    ``runs["run_dir"]`` is relative to ``root`` (the results folder).
    """
    curves: dict[str, np.ndarray] = {}
    runs = plain_runs(runs)
    ok = runs[(runs["status"] == "ok") & np.isclose(runs["beta"], beta)]
    for key, group in _by_learner(ok):
        rewards = [pd.read_csv(Path(root) / d / "episodes.csv")["reward_aud"].to_numpy() for d in group["run_dir"]]
        n = min(len(r) for r in rewards)
        curves[key] = np.stack([r[:n] for r in rewards])
    return curves


def learner_row(algo: str, base: str = "none") -> str:
    """A learner's name in Table I and its key in the figures: ``sacl``, or ``sacl (residual on
    mpc)`` for a residual learner."""
    return algo if base == "none" else f"{algo} (residual on {base})"


def _by_learner(runs: pd.DataFrame):
    """``(key, runs)`` per learner (:func:`learner_row` of its algorithm and ``base``), in the order
    the runs come."""
    base = runs["base"].fillna("none") if "base" in runs else pd.Series("none", index=runs.index)
    keys = [learner_row(a, b) for a, b in zip(runs["algo"], base, strict=True)]
    return runs.groupby(pd.Series(keys, index=runs.index, name="learner"), sort=False)


def learner_label(key: str) -> str:
    """A learner key of :func:`_by_learner` for a legend (``SACL``, ``SAC (penalty) (residual on mpc)``)."""
    algo, _, rest = key.partition(" ")
    return ALGO_LABELS.get(algo, algo) + (f" {rest}" if rest else "")


def plot_reward_convergence(runs: pd.DataFrame, beta: float, path: Path, smooth: int = 5) -> Path:
    """Fig. 2 into ``path``; run folders are read relative to ``path``'s folder."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for algo, r in convergence_curves(runs, beta, Path(path).parent).items():
        sm = np.stack([_moving_average(row, smooth) for row in r])
        ep = np.arange(1, sm.shape[1] + 1)
        ax.plot(ep, sm.mean(axis=0), label=f"{learner_label(algo)} ({len(r)} seeds)")
        if len(r) > 1:
            ax.fill_between(ep, sm.min(axis=0), sm.max(axis=0), alpha=0.2)
    ax.set_xlabel("training episode (one day)")
    ax.set_ylabel("episode reward (AUD)")
    ax.set_title("Reward convergence")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=120))
    plt.close(fig)
    return path


def plot_station_power(steps: pd.DataFrame, path: Path, day: int = 0, station: int = 0, label: str = "SACL") -> Path:
    d = steps[steps["day_index"] == day]
    if d.empty:
        raise ValueError(f"figure 3: no recorded steps for test day {day}")
    hours = d["hour"].to_numpy()
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    ax.step(hours, d[f"station_net_kw_s{station}"], where="post", label=f"net power ({label})")
    ax.step(hours, d[f"pv_kw_s{station}"], where="post", label="PV", color="tab:orange")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("hour of day")
    ax.set_ylabel("power (kW, + = import)")
    ax2 = ax.twinx()
    ax2.step(hours, d["buy_aud_per_kwh"], where="post", color="tab:red", ls="--", label="buy price")
    ax2.step(hours, d["sell_aud_per_kwh"], where="post", color="tab:green", ls="--", label="sell price")
    ax2.set_ylabel("price (AUD/kWh)")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="upper left", fontsize=8)
    ax.set_title(f"Station {station} on test day {day}")
    fig.tight_layout()
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=120))
    plt.close(fig)
    return path


def violation_amounts(voltages: np.ndarray, v_lower: float, v_upper: float) -> np.ndarray:
    """Violation amount of every violating bus-step, p.u. (eq. 15 per bus), 1-D."""
    amount = np.maximum(voltages - v_upper, 0.0) + np.maximum(v_lower - voltages, 0.0)
    return amount[amount > 0]


def plot_vva_histogram(amounts: dict[float, np.ndarray], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    nonempty = [a for a in amounts.values() if a.size]
    top = max((a.max() for a in nonempty), default=1e-3)
    bins = np.linspace(0.0, top, 21)
    for beta, a in sorted(amounts.items()):
        ax.hist(a, bins=bins, alpha=0.5, label=f"beta = {beta:g} ({a.size} violations)")
    ax.set_xlabel("voltage violation amount per bus-step (p.u.)")
    ax.set_ylabel("frequency")
    ax.set_title("Voltage violation amounts, SACL on the test days")
    ax.legend()
    fig.tight_layout()
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=120))
    plt.close(fig)
    return path


def plot_beta_sweep(runs: pd.DataFrame, path: Path) -> Path:
    """Fig. 4, second view: SACL's test-day VVN and VVA (exact AC, totals over the test days)
    against beta, mean over the runs at each beta, with the final multiplier lambda annotated."""
    sacl = runs[(runs["status"] == "ok") & (runs["algo"] == "sacl")]
    by_beta = sacl.groupby("beta")[[c for c in ("vvn", "vva_pu", "final_lambda") if c in sacl]].mean()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.0, 3.6))
    a1.plot(by_beta.index, by_beta["vvn"], "o-")
    a2.plot(by_beta.index, by_beta["vva_pu"], "o-", color="C1")
    for b, row in by_beta.iterrows() if "final_lambda" in by_beta else ():
        a1.annotate(f"lambda {row['final_lambda']:.2g}", (b, row["vvn"]), textcoords="offset points", xytext=(4, 6),
                    fontsize=8)
    a1.set_xlabel("beta")
    a1.set_ylabel("VVN, test days (bus-steps, AC)")
    a2.set_xlabel("beta")
    a2.set_ylabel("VVA, test days (p.u., AC)")
    fig.suptitle("SACL against the VVN / VVA weight beta of eq. (16)")
    fig.tight_layout()
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=120))
    plt.close(fig)
    return path


def learning_curves(runs: pd.DataFrame, beta: float, root: Path) -> dict[str, pd.DataFrame]:
    """Per algorithm: the ``learning_curve.csv`` rows of its finished runs at ``beta``, stacked,
    with a ``seed`` column (runs without the file, e.g. ``eval_every_episodes: 0``, and runs trained
    behind the safety filter are left out)."""
    out: dict[str, pd.DataFrame] = {}
    runs = plain_runs(runs)
    ok = runs[(runs["status"] == "ok") & np.isclose(runs["beta"], beta)] if len(runs) else runs
    for key, group in _by_learner(ok):
        frames = []
        for seed, run_dir in zip(group["seed"], group["run_dir"], strict=True):
            path = Path(root) / run_dir / "learning_curve.csv"
            if path.exists():
                frames.append(pd.read_csv(path).assign(seed=int(seed)))
        if frames:
            out[key] = pd.concat(frames, ignore_index=True)
    return out


def plot_learning_curves(curves: dict[str, pd.DataFrame], references: dict[str, pd.Series], path: Path) -> Path:
    """Fig. 5: held-out cost (AUD) and VVN against training day, mean ± std over seeds; where a run
    logged SACL's multiplier (``learning_curve.csv``'s ``lambda``), a third panel shows its trajectory."""
    with_lambda = {algo: frame for algo, frame in curves.items()
                   if "lambda" in frame and bool(np.isfinite(frame["lambda"].to_numpy(dtype=float)).any())}
    panels = [("cost_aud", "cost over the held-out days (AUD)"), ("vvn", "VVN (bus-steps)")]
    fig, axes = plt.subplots(1, 3 if with_lambda else 2, figsize=(15.0 if with_lambda else 10.0, 4.0))
    if with_lambda:
        ax = axes[2]
        for algo, frame in with_lambda.items():
            stats = frame.groupby("train_days")["lambda"].agg(["mean", "std"]).fillna(0.0)
            days = stats.index.to_numpy(dtype=float)
            line, = ax.plot(days, stats["mean"], label=learner_label(algo))
            ax.fill_between(days, stats["mean"] - stats["std"], stats["mean"] + stats["std"], color=line.get_color(), alpha=0.2)
        ax.set_xlabel("training day")
        ax.set_ylabel("Lagrange multiplier lambda (train/lambda)")
        ax.grid(alpha=0.3)
    for ax, (metric, label) in zip(axes[:2], panels, strict=True):
        for algo, frame in curves.items():
            stats = frame.groupby("train_days")[metric].agg(["mean", "std"]).fillna(0.0)
            days = stats.index.to_numpy(dtype=float)
            line, = ax.plot(days, stats["mean"], label=learner_label(algo))
            ax.fill_between(days, stats["mean"] - stats["std"], stats["mean"] + stats["std"],
                            color=line.get_color(), alpha=0.2)
        for (name, totals), style in zip(references.items(), ("--", ":", "-.", (0, (1, 3))), strict=False):
            ax.axhline(float(totals[metric]), color="k", linestyle=style, linewidth=1.0, label=name)
        ax.set_xlabel("training day")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=120))
    plt.close(fig)
    return path


def training_violations(runs: pd.DataFrame, root: Path) -> dict[str, np.ndarray]:
    """Per run label (``"sacl"``, ``"sacl+filter"``, ...): AC violations (bus-steps) per training
    day of each finished run, ``(n_runs, n_days)`` (``episodes.csv``'s ``vvn``)."""
    out: dict[str, list[np.ndarray]] = {}
    ok = runs[runs["status"] == "ok"] if len(runs) else runs
    for _, r in ok.iterrows():
        path = Path(root) / r["run_dir"] / "episodes.csv"
        if not path.exists():
            continue
        label = str(r["algo"]) + ("+filter" if bool(r.get("safety_filter", False)) else "")
        out.setdefault(label, []).append(pd.read_csv(path)["vvn"].to_numpy(dtype=float))
    return {k: np.stack([x[:min(len(y) for y in v)] for x in v]) for k, v in out.items()}


def plot_training_violations(curves: dict[str, np.ndarray], path: Path, smooth: int = 5) -> Path:
    """Fig. 6: violations per training day, with and without the safety filter, mean over runs."""
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    algos = sorted({k.split("+")[0] for k in curves})
    for i, algo in enumerate(algos):
        for label, style in ((algo, "-"), (algo + "+filter", "--")):
            if label not in curves:
                continue
            c = curves[label]
            sm = _moving_average(c.mean(axis=0), smooth)
            name = ALGO_LABELS.get(algo, algo) + (" + safety filter" if label.endswith("+filter") else "")
            ax.plot(np.arange(1, sm.size + 1), sm, style, color=f"C{i}",
                    label=f"{name} ({len(c)} run{'s' if len(c) > 1 else ''}, {c.sum(axis=1).mean():.0f} in total)")
    ax.set_xlabel("training day")
    ax.set_ylabel("AC violations per training day (bus-steps)")
    ax.set_title(f"Violations during training, with and without the safety filter (moving average of {smooth} days)",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=120))
    plt.close(fig)
    return path


def make_figures(out_dir: str | Path, runs: pd.DataFrame, config,
                 references: dict[str, pd.Series] | None = None) -> dict[str, str]:
    """Draw the figures into ``out_dir`` from the finished runs of a sweep.

    Returns ``{figure file: "written" or the reason it could not be drawn}``; a figure whose
    runs all failed is reported, not silently skipped. ``references``: Table I totals of the
    reference policies (name -> totals), drawn as lines in Fig. 5. Runs trained behind the safety
    filter (``runs["safety_filter"]``) appear only in Fig. 6.
    """

    out = Path(out_dir)
    report: dict[str, str] = {}
    filtered = runs["safety_filter"].fillna(False).astype(bool) if len(runs) and "safety_filter" in runs else None
    if filtered is not None and filtered.any():
        seeds = set(runs.loc[filtered, "seed"])
        both = runs[runs["algo"].isin(set(runs.loc[filtered, "algo"])) & runs["seed"].isin(seeds)
                    & np.isclose(runs["beta"], float(config.env.beta))]
        curves = training_violations(both, out)
        if any(k.endswith("+filter") for k in curves):
            plot_training_violations(curves, out / "fig6_training_violations.png")
            report["fig6_training_violations.png"] = "written"
        else:
            report["fig6_training_violations.png"] = "no run trained behind the safety filter finished"
        runs = runs[~filtered]
    else:
        report["fig6_training_violations.png"] = "no run trained behind the safety filter (filtered_training_seeds 0)"
    env_cfg = env_config(config)
    beta = float(env_cfg.beta)
    ok = runs[runs["status"] == "ok"] if len(runs) else runs
    if len(ok):
        plot_reward_convergence(runs, beta, out / "fig2_reward_convergence.png")
        report["fig2_reward_convergence.png"] = "written"
    else:
        report["fig2_reward_convergence.png"] = "no training run finished"
    sacl = ok[(ok["algo"] == "sacl") & np.isclose(ok["beta"], beta)].sort_values("seed") if len(ok) else ok
    if len(sacl):
        steps = pd.read_csv(evaluation_dir(out, sacl.iloc[0]["run_dir"]) / "steps.csv")
        plot_station_power(steps, out / "fig3_station_power.png")
        report["fig3_station_power.png"] = "written"
    else:
        report["fig3_station_power.png"] = f"no SACL run at beta = {beta:g} finished"
    curves = learning_curves(runs, beta, out)
    if curves:
        plot_learning_curves(curves, references or {}, out / "fig5_learning_curves.png")
        report["fig5_learning_curves.png"] = "written"
    else:
        report["fig5_learning_curves.png"] = "no finished run has learning_curve.csv (train.eval_every_episodes: 0?)"
    amounts = {}
    for b, group in (ok[ok["algo"] == "sacl"].groupby("beta") if len(ok) else []):
        run_dir = group.sort_values("seed").iloc[0]["run_dir"]
        volts = np.load(evaluation_dir(out, run_dir) / "voltages.npy")
        amounts[float(b)] = violation_amounts(volts, env_cfg.v_lower, env_cfg.v_upper)
    if amounts:
        plot_vva_histogram(amounts, out / "fig4_vva_histogram.png")
        report["fig4_vva_histogram.png"] = "written"
        plot_beta_sweep(ok, out / "fig4_beta_sweep.png")
        report["fig4_beta_sweep.png"] = "written"
    else:
        report["fig4_vva_histogram.png"] = "no SACL run finished"
        report["fig4_beta_sweep.png"] = "no SACL run finished"
    return report


def evaluation_dir(root: str | Path, run_dir: str | Path) -> Path:
    """The evaluation folder of a run listed in ``runs.csv`` (``run_dir`` relative to ``root``)."""
    return Path(root) / run_dir / "evaluation"
