"""Voltage models: bus voltage magnitudes from per-bus net consumption.

Every model implements the same small interface (:class:`VoltageModel`)::

    v_pu = model.voltages(p_kw_per_bus, q_kvar_per_bus)   # (n_bus,) -> (n_bus,)

where ``p_kw_per_bus`` / ``q_kvar_per_bus`` are the NET CONSUMPTION at each bus in kW / kvar
(load positive, injection negative; base loads included; the slack entry is ignored) and
``v_pu`` are voltage magnitudes in p.u. in bus-index order. Models are built by name with
:func:`make_voltage_model`:

``"lindistflow"`` (:class:`LinDistFlow`, default)
    The paper's eq. (11), the simplified DistFlow model linear in ``v``:
    ``v_m = v_n - (r_nm P_nm + x_nm Q_nm) / v_0`` with branch flows equal to the sum of the
    consumption downstream (losses neglected, eqs. 7-8). Unrolled along the tree this is
    ``v = v_0 - (R p + X q) / v_0`` with the path-resistance / path-reactance matrices
    ``R = A diag(r) A^T``, ``X = A diag(x) A^T`` (``A`` the path incidence), computed once;
    each call is one matrix-vector product with ``[R X] / (v_0 S_base)``.
``"ac"`` (:class:`LightSimAC`)
    Exact AC power flow (Newton-Raphson, KLU) with lightsim2grid's ``LSGrid`` built by
    ``lightsim2grid.network.init_from_pandapower`` from the same net (one load per bus),
    warm-started from the previous call's complex voltages. Per call: two vectorised,
    masked load updates (``update_loads_p`` / ``update_loads_q``) and one ``ac_pf``.
    Non-convergence: the solve is retried once from a flat start; if that fails too,
    :class:`PowerFlowDivergedError` is RAISED (never a stale voltage).
``"pandapower"`` (:class:`PandapowerAC`)
    ``pandapower.runpp`` on a private copy of the net (one load per bus); the slow reference.
    Raises :class:`PowerFlowDivergedError` when runpp does not converge.
"""

from __future__ import annotations

import warnings
from typing import Protocol, runtime_checkable

import numpy as np

from evsafe.grid.network import RadialNetwork, case33bw, non_slack_buses, per_bus_load_net


class PowerFlowDivergedError(RuntimeError):
    """The AC power flow did not converge for the given injections (voltage collapse or a
    physically infeasible operating point)."""


@runtime_checkable
class VoltageModel(Protocol):
    """Voltage magnitudes from per-bus net consumption (see the module docstring)."""

    name: str
    n_bus: int

    def voltages(self, p_kw_per_bus: np.ndarray, q_kvar_per_bus: np.ndarray) -> np.ndarray:
        """Voltage magnitude per bus, p.u., shape ``(n_bus,)``."""
        ...

    def reset(self) -> None:
        """Forget any warm-start state (called by the env at every episode start)."""
        ...


def _check_shapes(model: VoltageModel, p: np.ndarray, q: np.ndarray) -> None:
    if p.shape != (model.n_bus,) or q.shape != (model.n_bus,):
        raise ValueError(
            f"{model.name}: p_kw_per_bus and q_kvar_per_bus must have shape ({model.n_bus},), "
            f"got {p.shape} and {q.shape}"
        )


class LinDistFlow:
    """The paper's linearised DistFlow voltage model, eq. (11) (see the module docstring).

    Attributes:
        r_path_pu: path-resistance matrix ``R``, p.u., shape ``(n_bus, n_bus)``;
            ``R[m, j]`` is the resistance common to the paths substation->m and substation->j.
        x_path_pu: path-reactance matrix ``X``, p.u., shape ``(n_bus, n_bus)``.
        sensitivity_pu_per_kw: ``dv/dp = -R / (v_0 S_base)``, p.u. per kW, shape ``(n_bus, n_bus)``
            (also ``dv/dq`` with ``X``: :attr:`sensitivity_pu_per_kvar`). ``v = v_0 + S_p p + S_q q``
            is exact for this model, so an LP can use these matrices directly.
    """

    name = "lindistflow"

    def __init__(self, network: RadialNetwork) -> None:
        self.network = network
        self.n_bus = network.n_bus
        self.v0_pu = network.v0_pu
        a = network.path_matrix()
        self.r_path_pu = a @ np.diag(network.r_pu) @ a.T
        self.x_path_pu = a @ np.diag(network.x_pu) @ a.T
        s_base_kva = network.sn_mva * 1e3
        self.sensitivity_pu_per_kw = -self.r_path_pu / (self.v0_pu * s_base_kva)
        self.sensitivity_pu_per_kvar = -self.x_path_pu / (self.v0_pu * s_base_kva)
        # one (n_bus, 2 n_bus) operator so a call is a single mat-vec on the stacked [p; q]
        self._m = np.ascontiguousarray(
            np.hstack([self.sensitivity_pu_per_kw, self.sensitivity_pu_per_kvar])
        )
        self._pq = np.zeros(2 * self.n_bus)
        self._slack = network.slack_bus
        #: no-load voltage per bus (``v0_pu`` times the transformers' off-nominal ratios; ``v0_pu``
        #: everywhere on case33bw): ``v = v_noload + S_p p + S_q q``
        self.v_noload_pu = (np.full(self.n_bus, self.v0_pu) if network.v_noload_pu is None
                            else np.array(network.v_noload_pu, dtype=float))

    def voltages(self, p_kw_per_bus: np.ndarray, q_kvar_per_bus: np.ndarray) -> np.ndarray:
        n = self.n_bus
        if p_kw_per_bus.shape != (n,) or q_kvar_per_bus.shape != (n,):
            _check_shapes(self, p_kw_per_bus, q_kvar_per_bus)
        pq = self._pq
        pq[:n] = p_kw_per_bus
        pq[n:] = q_kvar_per_bus
        # the slack column of R and X is zero (no line upstream of the substation), so the
        # slack entry of p / q is ignored automatically.
        v = self._m @ pq  # eq. (11), unrolled: v = v0 - (R p + X q) / v0
        v += self.v_noload_pu
        return v

    def reset(self) -> None:
        """Stateless: nothing to reset."""


class LightSimAC:
    """Exact AC power flow with lightsim2grid, warm-started (see the module docstring).

    Args:
        network: the radial network.
        tol_pu: Newton-Raphson tolerance on the power mismatch, p.u. of ``sn_mva``.
        max_iter: Newton-Raphson iterations per attempt.
    """

    name = "ac"

    def __init__(self, network: RadialNetwork, tol_pu: float = 1e-10, max_iter: int = 20) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # lightsim2grid / pandapower deprecation chatter
            # heavy C++ solver, imported for the AC model only
            from lightsim2grid.network import init_from_pandapower

            self._grid = init_from_pandapower(per_bus_load_net(network))
        self._grid.deactivate_result_computation()
        self.network = network
        self.n_bus = network.n_bus
        self.tol_pu = float(tol_pu)
        self.max_iter = int(max_iter)
        self._load_bus = non_slack_buses(network)
        self._mask = np.ones(self._load_bus.shape[0], dtype=bool)
        self._flat = np.full(self.n_bus, network.v0_pu, dtype=np.complex128)
        if network.v_noload_pu is not None and network.angle_noload_deg is not None:
            # flat start at the no-load voltages, transformer phase shifts included (a 150 degree
            # HV/MV shift does not converge from 1 + 0j)
            self._flat = network.v_noload_pu * np.exp(1j * np.deg2rad(network.angle_noload_deg))
        self._v = self._flat.copy()
        #: Newton-Raphson attempts that had to fall back to a flat start (diagnostic).
        self.n_flat_restarts = 0

    def voltages(self, p_kw_per_bus: np.ndarray, q_kvar_per_bus: np.ndarray) -> np.ndarray:
        if p_kw_per_bus.shape != (self.n_bus,) or q_kvar_per_bus.shape != (self.n_bus,):
            _check_shapes(self, p_kw_per_bus, q_kvar_per_bus)
        g = self._grid
        g.update_loads_p(self._mask, p_kw_per_bus[self._load_bus] * 1e-3)  # kW -> MW
        g.update_loads_q(self._mask, q_kvar_per_bus[self._load_bus] * 1e-3)  # kvar -> Mvar
        v = g.ac_pf(self._v, self.max_iter, self.tol_pu)  # warm start from the previous solution
        if v.shape[0] == 0:
            self.n_flat_restarts += 1
            v = g.ac_pf(self._flat.copy(), 2 * self.max_iter, self.tol_pu)
            if v.shape[0] == 0:
                self._v = self._flat.copy()
                raise PowerFlowDivergedError(
                    f"ac (lightsim2grid) power flow did not converge (warm and flat start, "
                    f"{self.max_iter} and {2 * self.max_iter} Newton iterations, tol {self.tol_pu} p.u.; "
                    f"error {g.get_algo().get_error()}) at total consumption "
                    f"{float(p_kw_per_bus.sum()):.1f} kW / {float(q_kvar_per_bus.sum()):.1f} kvar"
                )
        self._v = v
        return np.abs(v)

    def reset(self) -> None:
        """Restart from a flat voltage profile (deterministic episodes)."""
        self._v = self._flat.copy()


class PandapowerAC:
    """``pandapower.runpp`` (Newton-Raphson) on a private per-bus-load copy of the net.

    Args:
        network: the radial network.
        tolerance_mva: runpp's mismatch tolerance, MVA.
    """

    name = "pandapower"

    def __init__(self, network: RadialNetwork, tolerance_mva: float = 1e-10) -> None:
        self.network = network
        self.n_bus = network.n_bus
        self.tolerance_mva = float(tolerance_mva)
        self.net = per_bus_load_net(network)
        self._load_bus = self.net.load.bus.to_numpy(dtype=np.int64)

    def voltages(self, p_kw_per_bus: np.ndarray, q_kvar_per_bus: np.ndarray) -> np.ndarray:
        import pandapower as pp  # heavy: the reference flow only, where it is asked for

        _check_shapes(self, p_kw_per_bus, q_kvar_per_bus)
        self.net.load["p_mw"] = p_kw_per_bus[self._load_bus] * 1e-3
        self.net.load["q_mvar"] = q_kvar_per_bus[self._load_bus] * 1e-3
        try:
            pp.runpp(self.net, tolerance_mva=self.tolerance_mva, max_iteration=30)
        except pp.LoadflowNotConverged as exc:
            raise PowerFlowDivergedError(
                f"pandapower runpp did not converge at total consumption "
                f"{float(p_kw_per_bus.sum()):.1f} kW / {float(q_kvar_per_bus.sum()):.1f} kvar"
            ) from exc
        return self.net.res_bus.vm_pu.to_numpy(dtype=float).copy()

    def reset(self) -> None:
        """Stateless between calls (runpp starts from its default initialisation)."""


#: The voltage models, and the names :func:`make_voltage_model` accepts (their ``name``s).
VOLTAGE_MODEL_CLASSES: tuple[type, ...] = (LinDistFlow, LightSimAC, PandapowerAC)
VOLTAGE_MODELS: tuple[str, ...] = tuple(cls.name for cls in VOLTAGE_MODEL_CLASSES)
#: The models a policy can train under (the others are too slow for training: pandapower's runpp
#: runs about 55 steps/s, docs/env.md).
TRAINING_VOLTAGE_MODELS: tuple[str, ...] = ("lindistflow", "ac")


def make_voltage_model(name: str, network: RadialNetwork | None = None, **kwargs) -> VoltageModel:
    """Build a voltage model by name (``"lindistflow"``, ``"ac"`` or ``"pandapower"``).

    Args:
        name: model name, see :data:`VOLTAGE_MODELS`.
        network: the network; ``case33bw`` when ``None``.
        **kwargs: passed to the model's constructor (e.g. ``tol_pu`` for ``"ac"``).

    Raises:
        ValueError: unknown name.
    """
    if network is None:
        network = RadialNetwork.from_pandapower(case33bw())
    classes = {cls.name: cls for cls in VOLTAGE_MODEL_CLASSES}
    if name not in classes:
        raise ValueError(f"voltage_model must be one of {VOLTAGE_MODELS}, got {name!r}")
    return classes[name](network, **kwargs)
