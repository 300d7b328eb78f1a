"""Evaluation of what a run folder or an experiment config names: a trained run's model, a reference policy.

:mod:`evsafe.evaluation` evaluates any policy on any scenario set; the functions here read the
experiment around it (``config.yaml``, the saved model, the run's scenario set, its residual base
and safety filter), so they live in the training layer, above evaluation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from evsafe.evaluation import (
    JUDGE_VOLTAGE_MODEL,
    EvaluationResult,
    baseline_policy,
    evaluate,
    make_eval_env,
)
from evsafe.safety import SafetyFilterConfig
from evsafe.training.builders import (
    build_scenarios,
    check_model_spaces,
    load_model,
    reference_env_config,
    system_env_config,
    wrap_residual,
)
from evsafe.training.config import load_config


def evaluate_run(run: str | Path, voltage_model: str | None = JUDGE_VOLTAGE_MODEL, out_dir: str | Path | None = None,
                 record_steps: bool = False, progress: bool = False, days: str = "test",
                 safety_filter: Any = None) -> tuple[EvaluationResult, Path]:
    """Evaluate the model of a run folder (``model.zip``, or the zip ``run`` names); writes the tables.

    ``days="test"``: all test days of the run's scenario set (never its validation days);
    ``"validation"``: the validation days carved from its train days (``data.validation_days >
    0``), where hyperparameters are chosen. ``progress=True`` shows a progress bar over the days
    on stderr. ``safety_filter``: ``None`` (default) evaluates as the run trained (behind the
    voltage safety filter when its config's ``safety_filter.enabled``); ``True`` behind the filter
    (the run's ``safety_filter`` settings); ``False`` without it; a ``SafetyFilterConfig`` behind the
    filter with those settings (``evaluate_baseline`` takes the same values). Filtered, the default folder's last
    part gets ``_filter`` appended (``evaluation/ac_filter``) and the table row is ``<algo>+filter``.
    """
    path = Path(run)
    run_dir = path if path.is_dir() else path.parent
    if not (run_dir / "config.yaml").exists():
        raise ValueError(f"{run} is not an evsafe run folder (no config.yaml)")
    config = load_config(run_dir / "config.yaml")
    if days not in ("test", "validation"):
        raise ValueError(f"evaluate_run: days must be 'test' or 'validation', got {days!r}")
    if days == "validation" and config.data.validation_days <= 0:
        raise ValueError(f"evaluate_run: {run_dir} has no validation days (data.validation_days is "
                         f"{config.data.validation_days})")
    model = load_model(path)
    scenarios = build_scenarios(config, carve=days == "validation")
    flt = run_filter_config(config, safety_filter)
    env = wrap_residual(make_eval_env(scenarios, voltage_model, config=system_env_config(config)), config)
    check_model_spaces(model, env, path)
    result = evaluate(model, env=env, record_steps=record_steps, progress=progress, safety_filter=flt)
    suffix = "_filter" if flt is not None else ""
    default_out = run_dir / "evaluation" / ("validation" if days == "validation" else "") / f"{result.voltage_model}{suffix}"
    out = Path(out_dir) if out_dir is not None else default_out
    result.write(out, name=config.algo + ("+filter" if flt is not None else ""))
    return result, out


def run_filter_config(config, safety_filter):
    """The safety filter an evaluation of ``config`` uses (a :class:`~evsafe.safety.SafetyFilterConfig`
    or ``None``): ``None`` -> the config's own (if ``enabled``), ``True`` -> the config's settings
    enabled, ``False`` -> none, a ``SafetyFilterConfig`` -> that one, enabled."""
    if isinstance(safety_filter, SafetyFilterConfig):
        return safety_filter.replace(enabled=True)
    if safety_filter is None:
        return config.safety_filter if config.safety_filter.enabled else None
    if safety_filter:
        return config.safety_filter.replace(enabled=True)
    return None


def evaluate_baseline(name: str, config, voltage_model: str | None = JUDGE_VOLTAGE_MODEL, out_dir: str | Path | None = None,
                      record_steps: bool = False, progress: bool = False,
                      safety_filter: Any = None, days: str = "test") -> EvaluationResult:
    """Evaluate a reference policy on the test days of ``config``'s scenarios; writes the tables.

    ``progress=True`` shows a progress bar over the days on stderr (the oracle solves each
    day's LP inside that loop, so the bar covers its solves too). ``safety_filter`` as in
    :func:`evaluate_run` (``None``: the config's ``safety_filter.enabled``); the policy's table
    row is then named ``<name>+filter``. ``days`` as in :func:`evaluate_run`: ``"test"`` (default)
    the test days of the full scenario set, the ones Table I reports, whatever ``data.validation_days``;
    ``"validation"`` the validation days carved from its train days.
    """
    if days not in ("test", "validation"):
        raise ValueError(f"evaluate_baseline: days must be 'test' or 'validation', got {days!r}")
    if days == "validation" and config.data.validation_days <= 0:
        raise ValueError(f"evaluate_baseline: the config has no validation days (data.validation_days is "
                         f"{config.data.validation_days})")
    flt = run_filter_config(config, safety_filter)
    scenarios = build_scenarios(config, carve=days == "validation")
    result = evaluate(baseline_policy(name), scenarios, voltage_model=voltage_model,
                      record_steps=record_steps, progress=progress, safety_filter=flt,
                      config=reference_env_config(config))
    if out_dir is not None:
        result.write(out_dir, name=name + ("+filter" if flt is not None else ""))
    return result
