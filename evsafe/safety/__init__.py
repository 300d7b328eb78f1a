"""The voltage safety filter: project any agent's charger powers onto the voltage-safe set.

* :class:`VoltageSafetyFilter`: per step, the charger powers nearest to the request (least squares)
  whose predicted voltages (LinDistFlow with the AC-safe oracle's loss correction) stay within
  ``[V_lower + margin, V_upper - margin]``, within eqs. (1)-(5) and never below the deadline floor
  (``protect_demand``); the least-violating powers where that is impossible.
* :class:`SafetyFilter`: a Gymnasium wrapper that applies it inside ``step`` (training and evaluation).
* :class:`SafetyFilterConfig`: its settings (the ``safety_filter:`` section of an experiment YAML).
* :func:`~evsafe.safety.qp.solve_filter_qp`: the QP, solved in numpy.

docs/safety.md has the method, the measured numbers and the margin's calibration.
"""

from evsafe.safety.filter import (
    DEFAULT_AC_FLOWS,
    DEFAULT_MARGIN_PU,
    FILTER_INFO_KEYS,
    SafetyFilter,
    SafetyFilterConfig,
    VoltageSafetyFilter,
    filter_config,
)
from evsafe.safety.qp import FilterQPResult, solve_filter_qp

__all__ = ["DEFAULT_AC_FLOWS", "DEFAULT_MARGIN_PU", "FILTER_INFO_KEYS", "FilterQPResult", "SafetyFilter",
           "SafetyFilterConfig", "VoltageSafetyFilter", "filter_config", "solve_filter_qp"]
