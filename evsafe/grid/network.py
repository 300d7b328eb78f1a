"""Radial distribution networks as data: case33bw (default), SimBench MV nets, mv_oberrhein.

Everything the voltage models need is read once from the pandapower net and stored in a
:class:`RadialNetwork`: per-bus nominal base load (kW / kvar), the radial tree of the
in-service lines (parent of every bus), and each line's series resistance and reactance
in per-unit of the net's own bases (``sn_mva`` and the bus nominal voltage ``vn_kv``).

Conventions shared by every voltage model (see :mod:`evsafe.grid.voltage`):

* buses are indexed by their pandapower index ``0 .. n_bus - 1``; bus 0 carries the
  external grid (the substation, slack bus, fixed at ``v0_pu``);
* power vectors are the NET CONSUMPTION at every bus in kW / kvar (load positive,
  injection negative), base load included; the slack entry is ignored.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pandapower is imported where a net is built, so the names below stay light
    import pandapower as pp

import warnings

from evsafe.grid.stations import StationSpec


def case33bw() -> pp.pandapowerNet:
    """A fresh pandapower ``case33bw`` net (33 buses, 12.66 kV, 3.715 MW / 2.3 Mvar nominal load)."""
    import pandapower.networks as pn  # heavy: imported where a net is built

    return pn.case33bw()


@dataclass(frozen=True)
class RadialNetwork:
    """A radial distribution network read from a pandapower net.

    Attributes:
        n_bus: number of buses.
        slack_bus: index of the external-grid bus (0 for case33bw).
        v0_pu: slack voltage magnitude, p.u.
        sn_mva: the net's power base, MVA (10 MVA for case33bw).
        parent: parent bus of every bus on the tree rooted at the slack, shape ``(n_bus,)``
            (``-1`` for the slack).
        r_pu: series resistance of the line feeding each bus from its parent, p.u., shape ``(n_bus,)``
            (0 for the slack).
        x_pu: series reactance of that line, p.u., shape ``(n_bus,)``.
        base_p_kw: nominal active base load per bus, kW, shape ``(n_bus,)``.
        base_q_kvar: nominal reactive base load per bus, kvar, shape ``(n_bus,)``.
        net: the pandapower net it was read from (never modified by evsafe).
    """

    n_bus: int
    slack_bus: int
    v0_pu: float
    sn_mva: float
    parent: np.ndarray
    r_pu: np.ndarray
    x_pu: np.ndarray
    base_p_kw: np.ndarray
    base_q_kvar: np.ndarray
    net: pp.pandapowerNet

    #: per-bus no-load voltage, p.u.: ``v0_pu`` times the off-nominal ratios of the transformers
    #: on the path from the slack (``v0_pu`` everywhere without transformers or taps)
    v_noload_pu: np.ndarray | None = None
    #: pandapower bus index of every bus in the net it was read from (before cleaning)
    source_bus: np.ndarray | None = None
    #: the registry name (:data:`NETWORK_NAMES`) or ``"custom"``
    name: str = "custom"
    #: per-bus no-load voltage angle, degrees (the transformers' phase shifts; the AC models'
    #: flat start)
    angle_noload_deg: np.ndarray | None = None
    #: per load of the cleaned net (its ``load`` table, in order): the bus it sits on, shape ``(n_load,)``
    load_bus: np.ndarray | None = None
    #: per load: nominal active power x ``scaling``, kW, shape ``(n_load,)`` (``base_p_kw`` sums them per bus)
    load_p_kw: np.ndarray | None = None
    #: per load: nominal reactive power x ``scaling``, kvar, shape ``(n_load,)``
    load_q_kvar: np.ndarray | None = None
    #: per load: the SimBench load profile its ``profile`` column names (``None`` for a load without
    #: one; the whole field ``None``: the load table has no ``profile`` column, as case33bw and mv_oberrhein)
    load_profile: tuple[str | None, ...] | None = None
    #: per load: its ``name`` (for error messages)
    load_name: tuple[str, ...] | None = None

    @classmethod
    def from_pandapower(cls, net: pp.pandapowerNet, name: str = "custom") -> RadialNetwork:
        """Read a radial pandapower net (see :func:`radial_net` for what is accepted).

        The net is cleaned first (:func:`radial_net`): a copy without out-of-service elements,
        switches and generators, with buses renumbered ``0 .. n_bus-1``. Each bus's parent branch
        is a line (r, x in p.u. of ``sn_mva`` and the bus's ``vn_kv``) or a two-winding
        transformer (short-circuit impedance ``vk`` / ``vkr`` on ``sn_mva``, its off-nominal tap
        ratio in :attr:`v_noload_pu`).

        Raises:
            ValueError: several or no external grids, a loop (naming the element closing it and
                the loop's buses and branches) or a bus not connected to the external grid (naming
                it and the buses of its island), 3-winding transformers, elements evsafe does not
                model (:func:`radial_net`).
        """
        net, source_bus = radial_net(net)
        n_bus = len(net.bus)
        slack = int(net.ext_grid.bus.iloc[0])
        v0 = float(net.ext_grid.vm_pu.iloc[0])
        sn_mva = float(net.sn_mva)
        vn_kv = net.bus.vn_kv.to_numpy(dtype=float)
        # branches: (from, to, r_pu, x_pu, ratio from->to, label); shift[k]: angle shift, degrees
        branches: list[tuple[int, int, float, float, float, str]] = []
        shift: list[float] = []
        for idx, ln in net.line.iterrows():
            z_base = vn_kv[int(ln.from_bus)] ** 2 / sn_mva
            r = ln.r_ohm_per_km * ln.length_km / ln.parallel / z_base
            x = ln.x_ohm_per_km * ln.length_km / ln.parallel / z_base
            branches.append((int(ln.from_bus), int(ln.to_bus), r, x, 1.0, _label("line", idx, ln)))
            shift.append(0.0)
        for idx, tr in net.trafo.iterrows():
            hv, lv = int(tr.hv_bus), int(tr.lv_bus)
            par = float(tr.get("parallel", 1) or 1)
            z = tr.vk_percent / 100.0 * sn_mva / tr.sn_mva * (tr.vn_lv_kv / vn_kv[lv]) ** 2 / par
            r = tr.vkr_percent / 100.0 * sn_mva / tr.sn_mva * (tr.vn_lv_kv / vn_kv[lv]) ** 2 / par
            x = float(np.sqrt(max(z * z - r * r, 0.0)))
            vn_hv, vn_lv = float(tr.vn_hv_kv), float(tr.vn_lv_kv)
            tap_pos, tap_neutral = tr.get("tap_pos"), tr.get("tap_neutral")
            step = tr.get("tap_step_percent")
            if all(v is not None and np.isfinite(v) for v in (tap_pos, tap_neutral, step)):
                k = 1.0 + (tap_pos - tap_neutral) * step / 100.0
                if tr.get("tap_side", "hv") == "lv":
                    vn_lv *= k
                else:
                    vn_hv *= k
            ratio = (vn_hv / vn_kv[hv]) / (vn_lv / vn_kv[lv])  # v_lv = v_hv / ratio at no load
            branches.append((hv, lv, r, x, ratio, _label("trafo", idx, tr)))
            sh = tr.get("shift_degree", 0.0)
            shift.append(float(sh) if sh is not None and np.isfinite(sh) else 0.0)
        # union-find in element order: the first branch joining two connected buses closes a loop
        root = list(range(n_bus))

        def find(b: int) -> int:
            while root[b] != b:
                root[b] = root[root[b]]
                b = root[b]
            return b

        adjacency: list[list[int]] = [[] for _ in range(n_bus)]
        for k, (a, b, *_rest) in enumerate(branches):
            ra, rb = find(a), find(b)
            if ra == rb:
                buses, via = _tree_path(adjacency, branches, b, a)  # b ... a, then branch k closes it
                loop = " - ".join(str(source_bus[v]) for v in (*buses, b))
                raise ValueError(
                    f"RadialNetwork: the net is meshed: {branches[k][5]} between buses "
                    f"{source_bus[a]} and {source_bus[b]} closes a loop: buses {loop} "
                    f"(pandapower indices), through {', '.join(branches[j][5] for j in (*via, k))}"
                )
            root[ra] = rb
            adjacency[a].append(k)
            adjacency[b].append(k)
        parent = np.full(n_bus, -1, dtype=np.int64)
        r_pu, x_pu = np.zeros(n_bus), np.zeros(n_bus)
        v_noload = np.full(n_bus, v0)
        angle = np.zeros(n_bus)
        seen = np.zeros(n_bus, dtype=bool)
        seen[slack] = True
        order = [slack]
        for bus in order:  # breadth-first from the substation
            for k in adjacency[bus]:
                a, b, r, x, ratio, _ = branches[k]
                child = b if a == bus else a
                if not seen[child]:
                    seen[child] = True
                    parent[child], r_pu[child], x_pu[child] = bus, r, x
                    v_noload[child] = v_noload[bus] / ratio if a == bus else v_noload[bus] * ratio
                    angle[child] = angle[bus] - shift[k] if a == bus else angle[bus] + shift[k]
                    order.append(child)
        if not seen.all():
            unreached = np.flatnonzero(~seen)
            island = sorted(_reach(adjacency, branches, int(unreached[0])))
            shown = ", ".join(str(source_bus[v]) for v in island[:20]) + (", ..." if len(island) > 20 else "")
            raise ValueError(
                f"RadialNetwork: the net is disconnected: bus {source_bus[unreached[0]]} is not connected "
                f"to the external grid; its island has {len(island)} bus(es): {shown} (pandapower indices); "
                f"{len(unreached)} bus(es) are unreached in all"
            )
        loads = net.load
        scale = loads.scaling.to_numpy(dtype=float)
        load_bus = loads.bus.to_numpy(dtype=np.int64)
        load_p = loads.p_mw.to_numpy(dtype=float) * scale * 1e3
        load_q = loads.q_mvar.to_numpy(dtype=float) * scale * 1e3
        base_p = np.zeros(n_bus)
        base_q = np.zeros(n_bus)
        np.add.at(base_p, load_bus, load_p)
        np.add.at(base_q, load_bus, load_q)
        profile = (tuple(v if isinstance(v, str) and v else None for v in loads.profile)
                   if "profile" in loads else None)
        names = tuple(str(v) for v in loads.name) if "name" in loads else tuple(f"load {i}" for i in loads.index)
        angle += float(net.ext_grid.va_degree.iloc[0]) if "va_degree" in net.ext_grid else 0.0
        for a in (parent, r_pu, x_pu, base_p, base_q, v_noload, source_bus, angle, load_bus, load_p, load_q):
            a.setflags(write=False)
        return cls(n_bus, slack, v0, sn_mva, parent, r_pu, x_pu, base_p, base_q, net,
                   v_noload, source_bus, name, angle, load_bus, load_p, load_q, profile, names)

    def electrical_depth(self) -> np.ndarray:
        """Path resistance from the slack to every bus, p.u. (the diagonal of LinDistFlow's R)."""
        depth = np.zeros(self.n_bus)
        for m in range(self.n_bus):
            b = m
            while b != self.slack_bus:
                depth[m] += self.r_pu[b]
                b = int(self.parent[b])
        return depth

    def path_matrix(self) -> np.ndarray:
        """Path incidence ``A``, shape ``(n_bus, n_bus)``: ``A[m, k] = 1`` when the line feeding bus
        ``k`` lies on the path from the substation to bus ``m``."""
        a = np.zeros((self.n_bus, self.n_bus))
        for m in range(self.n_bus):
            b = m
            while b != self.slack_bus:
                a[m, b] = 1.0
                b = int(self.parent[b])
        return a

    def check_station_buses(self, stations: Sequence[StationSpec], field: str = "stations") -> None:
        """Raise ``ValueError`` naming ``field`` when a station bus is not a load bus of the network
        (not in ``1 .. n_bus-1``, or the slack bus)."""
        for k, s in enumerate(stations):
            if not 0 <= s.bus < self.n_bus or s.bus == self.slack_bus:
                raise ValueError(
                    f"{field}[{k}].bus = {s.bus} is not a non-slack bus of the network "
                    f"(valid: 0..{self.n_bus - 1} except slack bus {self.slack_bus})"
                )


def _label(kind: str, idx, row) -> str:
    """``"line 7 (name)"`` for error messages (``"line 7"`` where the element has no name)."""
    name = row.get("name")
    return f"{kind} {idx}" + (f" ({name})" if isinstance(name, str) and name else "")


def _reach(adjacency: list[list[int]], branches: list[tuple], start: int) -> dict[int, tuple[int, int]]:
    """Breadth-first search from ``start`` on ``adjacency`` (branch indices per bus into
    ``branches``: ``(from, to, ...)``): every bus reached, with the bus and branch it was reached
    from (``(-1, -1)`` for ``start``)."""
    previous: dict[int, tuple[int, int]] = {start: (-1, -1)}
    queue = [start]
    for bus in queue:
        for k in adjacency[bus]:
            a, b = branches[k][0], branches[k][1]
            other = b if a == bus else a
            if other not in previous:
                previous[other] = (bus, k)
                queue.append(other)
    return previous


def _tree_path(adjacency: list[list[int]], branches: list[tuple], start: int, goal: int) -> tuple[list[int], list[int]]:
    """The buses ``start ... goal`` and the branches between them on the (loop-free) graph
    ``adjacency`` (as :func:`_reach`)."""
    previous = _reach(adjacency, branches, start)
    buses, via, bus = [goal], [], goal
    while previous[bus][0] != -1:
        bus, k = previous[bus]
        buses.append(bus)
        via.append(k)
    return buses[::-1], via[::-1]


#: pandapower element tables that RadialNetwork does not model: refused when they hold an
#: in-service element (their power or branch would be missing from LinDistFlow and differ in AC)
UNSUPPORTED_TABLES = ("impedance", "dcline", "shunt", "ward", "xward", "tcsc", "svc", "ssc", "vsc", "motor",
                      "asymmetric_load", "asymmetric_sgen")


def per_bus_load_net(network: RadialNetwork) -> pp.pandapowerNet:
    """A copy of ``network.net`` whose loads are replaced by exactly one load per non-slack bus
    (load ``k`` sits on bus ``network.non_slack_buses()[k]``), all at 0 MW / 0 Mvar.

    Setting load ``k`` to the bus's net consumption reproduces any combination of base load,
    EV charging and PV on that bus (constant-power loads add up), so the AC models can take
    the voltage-model interface's per-bus vectors as they are.
    """
    import pandapower  # heavy: imported where a net is built

    net = copy.deepcopy(network.net)
    net.load.drop(net.load.index, inplace=True)
    for bus in non_slack_buses(network):
        pandapower.create_load(net, bus=int(bus), p_mw=0.0, q_mvar=0.0)
    return net


def non_slack_buses(network: RadialNetwork) -> np.ndarray:
    """Indices of every bus except the slack, ascending."""
    return np.array([b for b in range(network.n_bus) if b != network.slack_bus], dtype=np.int64)


def radial_net(net: pp.pandapowerNet) -> tuple[pp.pandapowerNet, np.ndarray]:
    """A cleaned copy of ``net`` that :class:`RadialNetwork` and the AC models share, and the
    original pandapower index of each of its buses.

    * out-of-service buses, lines, transformers and loads are dropped;
    * open line / transformer switches take their element out; closed ones are removed
      (ideal); buses joined by a closed bus-bus switch are fused into one;
    * the net's own generation (``sgen``, ``gen``, ``storage``) is removed: evsafe models PV at
      the stations only, and the base load is the ``load`` table's nominal ``p_mw`` / ``q_mvar``
      (times ``scaling``);
    * buses are renumbered ``0 .. n_bus-1`` in their original order.

    Raises:
        ValueError: not exactly one in-service external grid, 3-winding transformers, or an
            in-service element of a table evsafe does not model (:data:`UNSUPPORTED_TABLES`:
            impedances, DC lines, shunts, wards, FACTS devices, motors, asymmetric loads / sgens).
    """
    import pandapower.toolbox as tb  # heavy: imported where a net is built

    net = copy.deepcopy(net)
    eg = net.ext_grid[net.ext_grid.in_service]
    if len(eg) != 1:
        raise ValueError(f"RadialNetwork: expected one in-service ext_grid, found {len(eg)}")
    if len(net.trafo3w) and net.trafo3w.in_service.any():
        raise ValueError("RadialNetwork: 3-winding transformers are not supported")
    for table in UNSUPPORTED_TABLES:
        df = net[table] if table in net else None
        if df is not None and len(df):
            active = df.index[df.in_service.astype(bool)] if "in_service" in df else df.index
            if len(active):
                raise ValueError(f"RadialNetwork: the net has {len(active)} in-service {table} element(s) "
                                 f"(first: index {active[0]}), which evsafe does not model; take them out of "
                                 f"service or remove them")
    for table in ("sgen", "gen", "storage", "ext_grid", "load", "line", "trafo", "shunt", "ward", "xward"):
        df = net[table]
        if len(df) and "in_service" in df:
            df.drop(df.index[~df.in_service.astype(bool)], inplace=True)
    for table in ("sgen", "gen", "storage", "trafo3w"):
        net[table].drop(net[table].index, inplace=True)
    sw = net.switch
    for et, table in (("l", "line"), ("t", "trafo")):
        open_ = sw[(sw.et == et) & ~sw.closed.astype(bool)].element.unique()
        net[table].drop([e for e in open_ if e in net[table].index], inplace=True)
    bus_sw = sw[(sw.et == "b") & sw.closed.astype(bool)]
    net.switch.drop(net.switch.index, inplace=True)
    for _, s in bus_sw.iterrows():  # fuse bus-bus couplers: keep the lower-indexed bus
        a, b = sorted((int(s.bus), int(s.element)))
        if a != b and b in net.bus.index and a in net.bus.index:
            tb.fuse_buses(net, a, b, drop=True)
    oos = net.bus.index[~net.bus.in_service.astype(bool)]
    if len(oos):
        tb.drop_buses(net, oos)
    source_bus = net.bus.index.to_numpy(dtype=np.int64).copy()
    tb.create_continuous_bus_index(net, start=0)
    return net, source_bus


# --- named networks --------------------------------------------------------------------------

def _simbench(code: str, drop_switch: str) -> pp.pandapowerNet:
    """A SimBench MV net in its normal switching state, radialised: the MV sectionalizer that
    couples the two (parallel) HV/MV transformers' busbars is opened, so each transformer feeds
    its own half of the feeders (loop switches are open already)."""

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import simbench  # heavy data package: only for the SimBench nets

        net = simbench.get_simbench_net(code)
    mask = net.switch.name.astype(str).str.contains(drop_switch)
    net.switch.loc[mask, "closed"] = False
    return net


def _mv_oberrhein() -> pp.pandapowerNet:
    """pandapower's ``mv_oberrhein`` (loads at their ``scaling``, normal switching state),
    the feeders of its first substation (``separation_by_sub=True``, the net of transformer 114):
    the whole net has two external grids."""

    import pandapower.networks as pn  # heavy: imported where a net is built

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        net0, _net1 = pn.mv_oberrhein(separation_by_sub=True)
    return net0


_BUILDERS = {
    "case33bw": case33bw,
    "1-MV-semiurb--0-sw": lambda: _simbench("1-MV-semiurb--0-sw", "MV Sectionalizer"),
    "1-MV-rural--0-sw": lambda: _simbench("1-MV-rural--0-sw", "MV Sectionalizer"),
    "mv_oberrhein": _mv_oberrhein,
}
#: Names :func:`load_network` accepts (``EVChargingGridConfig.network``); ``case33bw`` is the default.
NETWORK_NAMES: tuple[str, ...] = tuple(_BUILDERS)
DEFAULT_NETWORK = "case33bw"
_CACHE: dict[str, RadialNetwork] = {}


def check_network_name(name: str, field: str = "network") -> str:
    """``name`` if it is a known network, else ``ValueError`` naming it and the known ones."""
    if not isinstance(name, str) or name not in _BUILDERS:
        raise ValueError(f"{field} must be one of {NETWORK_NAMES}, got {name!r}")
    return name


def load_network(name: str = DEFAULT_NETWORK) -> RadialNetwork:
    """The named :class:`RadialNetwork` (built once per process, then shared: it is immutable
    and every voltage model copies the pandapower net it needs).

    Raises:
        ValueError: unknown name (the message lists :data:`NETWORK_NAMES`).
    """
    check_network_name(name)
    if name not in _CACHE:
        _CACHE[name] = RadialNetwork.from_pandapower(_BUILDERS[name](), name=name)
    return _CACHE[name]


def reconfigured_network(name: str, close: tuple[int, int], open_: tuple[int, int]) -> RadialNetwork:
    """The named network with its switching state changed: the line between the buses ``close``
    (an out-of-service tie line, e.g. one of case33bw's five) put in service and the in-service
    line between the buses ``open_`` taken out. The result must still be radial and connected
    (:meth:`RadialNetwork.from_pandapower` checks and names what is wrong); its name records the
    change, e.g. ``"case33bw (close 8-14, open 12-13)"``.

    Raises:
        ValueError: an unknown network, or no line (of the right state) between a pair of buses.
    """
    check_network_name(name)
    net = _BUILDERS[name]()
    for pair, in_service, what in ((close, False, "close"), (open_, True, "open")):
        a, b = (int(bus) for bus in pair)
        ends = net.line[["from_bus", "to_bus"]].to_numpy()
        match = net.line.index[((ends[:, 0] == a) & (ends[:, 1] == b)) | ((ends[:, 0] == b) & (ends[:, 1] == a))]
        match = [i for i in match if bool(net.line.at[i, "in_service"]) == in_service]
        if not match:
            state = "out-of-service (tie)" if not in_service else "in-service"
            raise ValueError(f"reconfigured_network: {name} has no {state} line between buses {a} and {b} to {what}")
        net.line.at[match[0], "in_service"] = not in_service
    label = f"{name} (close {close[0]}-{close[1]}, open {open_[0]}-{open_[1]})"
    return RadialNetwork.from_pandapower(net, name=label)

