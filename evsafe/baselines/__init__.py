"""Reference policies every controller is measured against.

* :func:`uncontrolled`: every EV charges at full power on arrival (no coordination).
* :func:`rule_based`: a transparent PV-first, off-peak, peak-V2G, voltage-aware heuristic.
* :func:`oracle`: the perfect-foresight optimum of the day (LP with cvxpy + HiGHS), planned on
  AC-corrected LinDistFlow voltages so that it is safe under exact AC wherever the day allows;
  ``oracle(voltage_model="lindistflow")`` is the paper's LinDistFlow-constrained optimum and
  ``oracle(voltage_limits=False)`` the cost floor of every policy.
* :func:`mpc`: model-predictive control, the oracle's LP re-solved every step on what is known
  then (the buy price known in advance: the TOU tariff, or a spot tariff's forecast; connected EVs;
  forecasts of PV, sell price and base load).

Each returns a :class:`evsafe.evaluation.DayPolicy` that :func:`evsafe.evaluate` accepts.
"""

from evsafe.baselines.mpc import (
           Forecast,
           Forecaster,
           MPCPolicy,
           PerfectForecaster,
           TrainMeanForecaster,
           mpc,
)
from evsafe.baselines.oracle import OraclePolicy, oracle
from evsafe.baselines.rule_based import RuleBasedPolicy, rule_based
from evsafe.baselines.uncontrolled import UncontrolledPolicy, uncontrolled

__all__ = ["Forecast", "Forecaster", "MPCPolicy", "OraclePolicy", "PerfectForecaster", "RuleBasedPolicy",
           "TrainMeanForecaster", "UncontrolledPolicy", "mpc", "oracle", "rule_based", "uncontrolled"]
