"""The VDA 5050 interface as one part of the live runtime: an async context manager.

``async with Vda5050Adapter(cfg, grid, core) as vda:`` connects to the broker (paho's thread)
and starts the publisher thread; the control loop then calls ``vda.commands(now)`` before each
tick, ``vda.on_tick(tick)`` (``observe(out, now)``) after it and ``vda.between_ticks()``
(``kick()``) between ticks (a CommandSource and TickSink of agv_runtime.runtime.parts); leaving
the block publishes OFFLINE and disconnects. Route checks of new orders run on their own worker thread
with the core's global planner (read-only, thread-safe). Nothing here waits on the network.
"""

from __future__ import annotations

import asyncio
import logging
import time

from agv_runtime import __version__
from agv_runtime.fleet.vda5050 import builders
from agv_runtime.fleet.vda5050.bridge import ThreadRouteRunner, Vda5050Bridge, make_machine
from agv_runtime.fleet.vda5050.mqtt import MqttTransport

log = logging.getLogger("agv.vda5050")


class Vda5050Adapter:
    """``cfg``: the runtime Config (``vda5050.*`` enabled); ``grid``: the map; ``core``: the
    RuntimeCore (its global planner checks routes, its C-space checks node positions)."""

    def __init__(self, cfg, grid, core, wall=time.time, close_timeout: float = 0.5):
        self.cfg = cfg
        self.ident = builders.identity_from_config(cfg)
        facts = builders.facts_from_config(cfg, __version__)
        self.transport = MqttTransport(cfg.vda5050, self.ident, facts, cfg.base_dir, wall=wall)
        self.routes = ThreadRouteRunner(core.global_planner)
        self.machine = make_machine(cfg, grid, core.global_planner.risk_map.cspace)
        self.bridge = Vda5050Bridge(self.machine, self.transport, self.routes)
        self.close_timeout = close_timeout

    async def __aenter__(self) -> Vda5050Adapter:
        self.transport.start()
        v = self.cfg.vda5050
        log.info("vda5050: %s, broker %s:%d, mapId %s", self.ident.topic("{order,instantActions,state,...}"),
                 v.broker_host, v.broker_port, self.machine.s.map_id)
        return self

    async def __aexit__(self, *exc) -> None:
        await asyncio.to_thread(self.close)

    def close(self) -> None:
        self.transport.close(self.close_timeout)
        self.routes.close()

    # The control loop's three calls (see Vda5050Bridge); as a part of the runtime
    # (agv_runtime.runtime.parts): a CommandSource and a TickSink.
    def commands(self, now: float) -> tuple:
        return self.bridge.commands(now)

    def on_tick(self, tick) -> None:
        self.bridge.observe(tick.output, tick.now)

    def between_ticks(self) -> None:
        self.bridge.kick()

    def observe(self, out, now: float) -> None:
        self.bridge.observe(out, now)

    def kick(self) -> None:
        self.bridge.kick()

    def status(self) -> dict:
        s = self.transport.status()
        s.update(order_id=self.machine.order_id, loop_cost_ms=round(self.bridge.cost_s * 1e3, 3),
                 machine=dict(self.machine.stats))
        return s
