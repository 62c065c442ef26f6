"""The MCAP channels every recording holds: topic -> schema name (message encoding JSON).

Every file registers all of them at its start, so a reader sees the full set even when a
channel had no message yet. Topics are a contract for replay and the Foxglove layout.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ChannelSpec:
    topic: str
    schema: str
    doc: str


CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec("/lidar/telegram", "agv.LidarTelegram", "raw LMS111 telegrams as received (replay input)"),
    ChannelSpec("/can/rx", "agv.CanFrames", "raw CAN frames received, in batches (one message per tick; replay input)"),
    ChannelSpec("/can/tx", "agv.CanFrames", "raw CAN frames sent, in batches (one message per tick)"),
    ChannelSpec("/scan", "foxglove.LaserScan", "decoded scans, robot frame base_link"),
    ChannelSpec("/pose", "foxglove.PoseInFrame", "pose estimate in the map frame"),
    ChannelSpec("/tf", "foxglove.FrameTransform", "map -> base_link from the pose estimate"),
    ChannelSpec("/map", "foxglove.Grid", "the occupancy map, once at the start of each file"),
    ChannelSpec("/plan", "foxglove.SceneUpdate", "global path and key points (on change)"),
    ChannelSpec("/planning_window", "foxglove.SceneUpdate", "the local planner's adaptive window and subgoal"),
    ChannelSpec("/tracks", "foxglove.SceneUpdate", "tracked obstacles: disk, velocity arrow and id per track (each new scan)"),
    ChannelSpec("/cmd", "agv.VelocityCommand", "the command sent to the wheels (and the planner's before safety)"),
    ChannelSpec("/wheels", "agv.WheelFeedback", "wheel drive feedback"),
    ChannelSpec("/planner/diagnostics", "agv.PlannerDiagnostics", "hybrid planner diagnostics per tick"),
    ChannelSpec("/health", "agv.Health", "safety verdict and runtime health per tick"),
    ChannelSpec("/log", "foxglove.Log", "log lines"),
    ChannelSpec("/runtime/tick", "agv.RuntimeTick", "everything each tick used and produced (replay input; never dropped)"),
)

# Replay needs these complete: the recorder keeps a reserve of queue room for them.
ESSENTIAL_TOPICS: frozenset[str] = frozenset({"/runtime/tick", "/lidar/telegram", "/can/rx"})

TOPICS: frozenset[str] = frozenset(c.topic for c in CHANNELS)
