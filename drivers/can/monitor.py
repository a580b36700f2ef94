"""`python -m drivers.can monitor`: the nodes on a bus and the rates of what they send.

A passive look for someone wiring a bus: every NodeStatus seen gives a node (id,
health, mode, uptime), each new node is asked its name once (GetNodeInfo), and
every transfer decoded is counted by source and type, so the table shows who
sends what how often (RawCommand at 50 Hz from the autopilot, esc.Status from
each ESC). Transfers that do not decode are counted too.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

import dronecan
from dronecan import transport

from drivers.can.bus import BusConfig, CanBus
from drivers.can.node import HEALTH_NAMES, MODE_NAMES, CanNode, GetNodeInfo, NodeIdentity

NodeStatus = dronecan.uavcan.protocol.NodeStatus
MONITOR_NAME = "org.jetpilot.monitor"


@dataclass
class SeenNode:
    node_id: int
    name: str = "?"
    health: str = "?"
    mode: str = "?"
    uptime_s: int = 0
    asked: bool = False
    rates: dict[str, int] = field(default_factory=dict)  # type name -> transfers in the window


class Monitor:
    def __init__(self, node: CanNode) -> None:
        self.node = node
        self.nodes: dict[int, SeenNode] = {}
        self.window_start = time.monotonic()
        self._asking: set[asyncio.Future[None]] = set()
        node.on_transfer = self._on_transfer

    def _on_transfer(self, received: transport.Transfer, _arrival: float) -> None:
        source = received.source_node_id
        if not source:
            return
        seen = self.nodes.setdefault(source, SeenNode(source))
        data_type = transport.get_dronecan_data_type(received.payload)
        name = data_type.full_name + (" (response)" if received.service_not_message else "")
        seen.rates[name] = seen.rates.get(name, 0) + 1
        if not received.service_not_message and data_type.default_dtid == NodeStatus.default_dtid:
            status = received.payload
            seen.health = HEALTH_NAMES.get(status.health, str(status.health))
            seen.mode = MODE_NAMES.get(status.mode, str(status.mode))
            seen.uptime_s = int(status.uptime_sec)
            if not seen.asked:
                seen.asked = True
                task = asyncio.ensure_future(self._ask_name(seen))
                self._asking.add(task)
                task.add_done_callback(self._asking.discard)

    async def _ask_name(self, seen: SeenNode) -> None:
        info = await self.node.request(GetNodeInfo.Request(), seen.node_id)
        if info is not None:
            seen.name = bytes(info.name).decode(errors="replace") or "?"
        else:
            seen.asked = False  # ask again with its next NodeStatus

    def snapshot(self) -> dict[str, Any]:
        """The table as data, with the rates over the window since the last snapshot."""
        now = time.monotonic()
        window = max(now - self.window_start, 1e-3)
        self.window_start = now
        nodes = []
        for node_id in sorted(self.nodes):
            seen = self.nodes[node_id]
            rates = {name: round(count / window, 1) for name, count in sorted(seen.rates.items())}
            seen.rates = {}
            nodes.append({"node_id": node_id, "name": seen.name, "health": seen.health,
                          "mode": seen.mode, "uptime_s": seen.uptime_s,
                          "rates_hz": rates})  # fmt: skip
        return {"bus": str(self.node.bus.config), "window_s": round(window, 2), "nodes": nodes,
                "refused": dict(self.node.report.counters)}  # fmt: skip


def print_table(snapshot: dict[str, Any], out: TextIO) -> None:
    print(f"{snapshot['bus']}: {len(snapshot['nodes'])} node(s), rates over "
          f"{snapshot['window_s']:.1f} s", file=out)  # fmt: skip
    print(f"  {'id':>3}  {'name':28} {'health':8} {'mode':15} {'uptime':>8}", file=out)
    for node in snapshot["nodes"]:
        print(f"  {node['node_id']:>3}  {node['name'][:28]:28} {node['health']:8} "
              f"{node['mode']:15} {node['uptime_s']:>7}s", file=out)  # fmt: skip
        for name, rate in node["rates_hz"].items():
            print(f"         {rate:8.1f} Hz  {name}", file=out)
    if snapshot["refused"]:
        refused = ", ".join(f"{k}={v}" for k, v in sorted(snapshot["refused"].items()))
        print(f"  undecodable: {refused}", file=out)
    out.flush()


async def monitor(config: BusConfig, node_id: int, interval_s: float, duration_s: float | None,
                  as_json: bool, out: TextIO) -> int:  # fmt: skip
    """Print the table every `interval_s` (or one JSON object at the end with `as_json`)."""
    node = CanNode(CanBus.open(config), NodeIdentity(node_id, MONITOR_NAME), listen_all=True)
    watcher = Monitor(node)
    status = asyncio.ensure_future(node.run())
    started = time.monotonic()
    try:
        while duration_s is None or time.monotonic() - started < duration_s:
            wait = interval_s if duration_s is None else min(
                interval_s, duration_s - (time.monotonic() - started))  # fmt: skip
            await asyncio.sleep(max(wait, 0.0))
            node.process_pending()
            if not as_json:
                print_table(watcher.snapshot(), out)
            for line in node.take_events():
                print(line, file=out, flush=True)
        if as_json:
            print(json.dumps(watcher.snapshot()), file=out, flush=True)
    finally:
        status.cancel()
        node.close()
    return 0
