"""Reference policies every controller is measured against.

* :func:`uncontrolled`: every EV charges at full power on arrival (no coordination).
* :func:`rule_based`: a transparent PV-first, off-peak, peak-V2G, voltage-aware heuristic.
* :func:`oracle`: the perfect-foresight optimum of the day (LP with cvxpy + HiGHS);
  ``oracle(voltage_limits=False)`` is the cost floor of every policy.

Each returns a :class:`evsafe.evaluation.DayPolicy` that :func:`evsafe.evaluate` accepts.
"""

from evsafe.baselines.oracle import OraclePolicy, oracle
from evsafe.baselines.rule_based import RuleBasedPolicy, rule_based
from evsafe.baselines.uncontrolled import UncontrolledPolicy, uncontrolled

__all__ = ["OraclePolicy", "RuleBasedPolicy", "UncontrolledPolicy", "oracle", "rule_based", "uncontrolled"]
