"""Reference policies every controller is measured against.

* :func:`uncontrolled`: every EV charges at full power on arrival (no coordination).
* :func:`rule_based`: a transparent PV-first, off-peak, peak-V2G, voltage-aware heuristic.
* :func:`oracle`: the perfect-foresight optimum of the day (an LP solved by HiGHS), planned on
  AC-corrected LinDistFlow voltages so that it is safe under exact AC wherever the day allows;
  ``oracle(voltage_model="lindistflow")`` is the paper's LinDistFlow-constrained optimum and
  ``oracle(voltage_limits=False)`` the cost floor of every policy.
* :func:`mpc`: model-predictive control, the oracle's LP re-solved every step on what is known
  then (the buy price known in advance: the TOU tariff, or a spot tariff's forecast; connected EVs;
  forecasts of PV, sell price and base load), in one HiGHS model per day edited between solves.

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


def reference_policy(name: str):
    """A fresh reference policy by name, one of :data:`REFERENCE_POLICY_NAMES` (``oracle``: AC-safe;
    ``oracle_lindistflow``: the paper's LinDistFlow-safe LP; ``oracle_unconstrained``: no
    voltage limits, the cost floor).

    Raises:
        ValueError: an unknown name (the known ones listed).
    """
    factories = {
        "uncontrolled": uncontrolled,
        "rule_based": rule_based,
        "mpc": mpc,
        "oracle": oracle,
        "oracle_lindistflow": lambda: oracle(voltage_model="lindistflow"),
        "oracle_unconstrained": lambda: oracle(voltage_limits=False),
    }
    if name not in factories:
        raise ValueError(f"unknown reference policy {name!r}; choose one of {', '.join(factories)}")
    return factories[name]()


#: Names :func:`reference_policy` accepts.
REFERENCE_POLICY_NAMES: tuple[str, ...] = ("uncontrolled", "rule_based", "mpc", "oracle", "oracle_lindistflow",
                                           "oracle_unconstrained")

__all__ = ["REFERENCE_POLICY_NAMES", "reference_policy", "Forecast", "Forecaster", "MPCPolicy", "OraclePolicy", "PerfectForecaster", "RuleBasedPolicy",
           "TrainMeanForecaster", "UncontrolledPolicy", "mpc", "oracle", "rule_based", "uncontrolled"]
