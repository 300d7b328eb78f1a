"""Resampling of piecewise-constant step series onto another step length.

A source series is read as piecewise constant: value ``x[k]`` holds over
``[k * src_dt_h, (k + 1) * src_dt_h)``. The target value of each new step is the
time-weighted mean of the source over that step. For a power series (kW) this is
energy preserving (kWh per new step = kWh of the source over the same hours); for a
price series (AUD/kWh) it is the mean price over the step.
"""

from __future__ import annotations

import numpy as np


def _check_grid(n_src: int, src_dt_h: float, dst_dt_h: float) -> int:
    for name, dt in (("src_dt_h", src_dt_h), ("dst_dt_h", dst_dt_h)):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"{name} must be a positive number of hours, got {dt!r}")
    span_h = n_src * src_dt_h
    n_dst = span_h / dst_dt_h
    if abs(n_dst - round(n_dst)) > 1e-9 * max(1.0, n_dst):
        raise ValueError(
            f"a span of {n_src} x {src_dt_h} h = {span_h} h is not a whole number of {dst_dt_h} h steps"
        )
    return int(round(n_dst))


def time_weighted_mean(values: np.ndarray, src_dt_h: float, dst_dt_h: float) -> np.ndarray:
    """Resample along axis 0 by time-weighted averaging.

    Args:
        values: shape ``(n_src, ...)``, piecewise constant over steps of ``src_dt_h`` hours.
        src_dt_h: source step, hours.
        dst_dt_h: target step, hours; ``n_src * src_dt_h`` must be a whole number of them.

    Returns:
        shape ``(n_src * src_dt_h / dst_dt_h, ...)``.
    """
    x = np.asarray(values, dtype=np.float64)
    n_dst = _check_grid(x.shape[0], src_dt_h, dst_dt_h)
    # Integral of the step function at the source edges, interpolated at the target edges
    # (exact, because the integral of a step function is piecewise linear).
    src_edges = np.arange(x.shape[0] + 1) * src_dt_h
    integral = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x * src_dt_h, axis=0)])
    dst_edges = np.minimum(np.arange(n_dst + 1) * dst_dt_h, src_edges[-1])
    flat = integral.reshape(integral.shape[0], -1)
    at = np.stack([np.interp(dst_edges, src_edges, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    out = np.diff(at, axis=0) / dst_dt_h
    return out.reshape((n_dst,) + x.shape[1:])


def resample_power_kw(power_kw: np.ndarray, src_dt_h: float, dst_dt_h: float) -> np.ndarray:
    """Energy-preserving resampling of a mean-power series (kW per step), axis 0."""
    return time_weighted_mean(power_kw, src_dt_h, dst_dt_h)


def resample_price(price: np.ndarray, src_dt_h: float, dst_dt_h: float) -> np.ndarray:
    """Mean price over each new step (AUD/kWh or AUD/MWh, unit unchanged), axis 0."""
    return time_weighted_mean(price, src_dt_h, dst_dt_h)


def steps_per_day(dt_h: float) -> int:
    """Number of ``dt_h``-hour steps in 24 h; ``ValueError`` if 24 h is not a whole number of steps."""
    return _check_grid(1, 24.0, dt_h)
