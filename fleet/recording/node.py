"""The recorder as a node kind (a plug-in of :mod:`fleet.plugins`): it hears every data
topic, says nothing, and hands each tick's messages to :class:`fleet.recording.sink.RerunSink`
(``observe(k, msgs)`` gets the messages published during tick ``k``; they arrive with tick
``k + 1``). It is outside the lockstep barrier and is started only on request (the launcher's
``extra_kinds``, unless ``--no-record``)."""

from __future__ import annotations

import logging
from typing import Any

from fleet import nodes
from fleet.scenario import Scenario
from fleet.wire.runtime import data_patterns

log = logging.getLogger("fleet.recording.node")

KIND = "recorder"  # the kind's name: a launcher starts it on request (extra_kinds)
NODE_ID = -1
ORDER = 99  # after every node that publishes
EXIT_TIMEOUT_S = 60.0  # at the end it may still be flushing its recording (longer while it makes progress)
DRAW_BEHIND_S = 2.0  # this far behind its run (in sim time), the recorder logs the data and skips drawing


class RecorderNode:
    kind = KIND
    name = KIND

    def __init__(self, s: Scenario, seed: int, ctx: nodes.RunContext):
        from fleet.recording.sink import RerunSink  # rerun is heavy: only the recorder's process loads it

        cfg = ctx.config
        info = {"transport": "zenoh", "clock": cfg["clock"], "rate": cfg.get("rate", 1.0), "run": ctx.run_id}
        self.subscriptions = data_patterns()
        # realtime: the host says how many ticks behind the wall clock each tick runs; far
        # behind, only the data is logged (a lockstep recording is always drawn in full)
        self.behind_ticks = 0
        self.draw_behind_ticks = max(1, round(DRAW_BEHIND_S / s.run.tick_s))
        self.sink = RerunSink(
            s,
            rrd_path=ctx.run_dir / "recording.rrd",
            url=cfg.get("rerun_url"),
            spawn_viewer=bool(cfg.get("viewer")),
            recording_id=ctx.run_id,
            seed=seed,
            info=info,
        )

    def tick(self, k: int, inbox: list[Any]) -> list[Any]:
        if k > 0:
            self.sink.observe(k - 1, inbox, draw=self.behind_ticks <= self.draw_behind_ticks)
        return []

    def finish(self) -> list[Any]:
        self.sink.close()
        if self.sink.ticks_undrawn:
            log.warning(
                "fell behind the run: %d of %d ticks logged without drawing", self.sink.ticks_undrawn, self.sink.ticks_observed
            )
        return []


def _build(s: Scenario, seed: int, index: int, ctx: nodes.RunContext | None) -> RecorderNode:
    if ctx is None:
        raise ValueError("the recorder node runs in a process of a run (in-process runs record through on_tick)")
    return RecorderNode(s, seed, ctx)


nodes.register(
    nodes.Kind(
        KIND,
        build=_build,
        count=lambda s: 0,
        node_id0=NODE_ID,
        order=ORDER,
        in_barrier=False,
        exit_timeout_s=EXIT_TIMEOUT_S,
    )
)
