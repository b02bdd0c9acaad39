"""The hand-off stream as ROS 2 messages in an MCAP file, with Foxglove scene updates beside it, so
that a tick-by-tick log opens in Foxglove (or any MCAP reader) with no glue.

Topics (every message stamped with the tick's time):
    /planning/trajectory   autoware_planning_msgs/msg/Trajectory: the hand-off, exactly as
                           Trajectory.to_autoware() gives it (the map frame when the ego's pose is
                           known, else base_link)
    /cogad/scene           foxglove_msgs/msg/SceneUpdate: the ego's box, the agents (recorded and
                           predicted), the road edges, the network's raw plan and the hand-off, in the
                           same frame, coloured as in the project's figures (cogad.figures.colours)

The message definitions are written out below in ROS 2's concatenated .msg form, which MCAP's ros2
profile embeds as the schema; readers decode with them, not with an installed ROS.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cogad.figures.colours import rgb
from cogad.safety.handoff import Trajectory, ros_time
from cogad.safety.types import BoxColumn, PredictedAgents, RoadBoundaries
from cogad.sim.frames import ego_to_world
from cogad.sim.road_map import clip_polyline_runs

TRAJECTORY_TOPIC = "/planning/trajectory"
SCENE_TOPIC = "/cogad/scene"
SEPARATOR = "\n" + "=" * 80 + "\n"

_COMMON = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
}
_AUTOWARE = {
    "autoware_planning_msgs/TrajectoryPoint": (
        "builtin_interfaces/Duration time_from_start\ngeometry_msgs/Pose pose\nfloat32 longitudinal_velocity_mps\n"
        "float32 lateral_velocity_mps\nfloat32 acceleration_mps2\nfloat32 heading_rate_rps\n"
        "float32 front_wheel_angle_rad\nfloat32 rear_wheel_angle_rad"),
}
_FOXGLOVE = {
    "foxglove_msgs/SceneEntityDeletion": "builtin_interfaces/Time timestamp\nuint8 MATCHING_ID=0\nuint8 ALL=1\n"
                                         "uint8 type\nstring id",
    "foxglove_msgs/SceneEntity": (
        "builtin_interfaces/Time timestamp\nstring frame_id\nstring id\nbuiltin_interfaces/Duration lifetime\n"
        "bool frame_locked\nfoxglove_msgs/KeyValuePair[] metadata\nfoxglove_msgs/ArrowPrimitive[] arrows\n"
        "foxglove_msgs/CubePrimitive[] cubes\nfoxglove_msgs/SpherePrimitive[] spheres\n"
        "foxglove_msgs/CylinderPrimitive[] cylinders\nfoxglove_msgs/LinePrimitive[] lines\n"
        "foxglove_msgs/TriangleListPrimitive[] triangles\nfoxglove_msgs/TextPrimitive[] texts\n"
        "foxglove_msgs/ModelPrimitive[] models"),
    "foxglove_msgs/KeyValuePair": "string key\nstring value",
    "foxglove_msgs/Color": "float64 r\nfloat64 g\nfloat64 b\nfloat64 a",
    "foxglove_msgs/ArrowPrimitive": "geometry_msgs/Pose pose\nfloat64 shaft_length\nfloat64 shaft_diameter\n"
                                    "float64 head_length\nfloat64 head_diameter\nfoxglove_msgs/Color color",
    "foxglove_msgs/CubePrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 size\nfoxglove_msgs/Color color",
    "foxglove_msgs/SpherePrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 size\nfoxglove_msgs/Color color",
    "foxglove_msgs/CylinderPrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 size\nfloat64 bottom_scale\n"
                                       "float64 top_scale\nfoxglove_msgs/Color color",
    "foxglove_msgs/LinePrimitive": (
        "uint8 LINE_STRIP=0\nuint8 LINE_LOOP=1\nuint8 LINE_LIST=2\nuint8 type\ngeometry_msgs/Pose pose\n"
        "float64 thickness\nbool scale_invariant\ngeometry_msgs/Point[] points\nfoxglove_msgs/Color color\n"
        "foxglove_msgs/Color[] colors\nuint32[] indices"),
    "foxglove_msgs/TriangleListPrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Point[] points\n"
                                           "foxglove_msgs/Color color\nfoxglove_msgs/Color[] colors\nuint32[] indices",
    "foxglove_msgs/TextPrimitive": "geometry_msgs/Pose pose\nbool billboard\nfloat64 font_size\nbool scale_invariant\n"
                                   "foxglove_msgs/Color color\nstring text",
    "foxglove_msgs/ModelPrimitive": "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nfoxglove_msgs/Color color\n"
                                    "bool use_embedded_materials\nstring url\nstring mime_type\nuint8[] data",
}


def _msgdef(main: str, dependencies: dict[str, str]) -> str:
    return main + "".join(f"{SEPARATOR}MSG: {name}\n{text}" for name, text in dependencies.items())


TRAJECTORY_MSGDEF = _msgdef("std_msgs/Header header\nautoware_planning_msgs/TrajectoryPoint[] points",
                            {**_AUTOWARE, **_COMMON})
SCENE_MSGDEF = _msgdef("foxglove_msgs/SceneEntityDeletion[] deletions\nfoxglove_msgs/SceneEntity[] entities",
                       {**_FOXGLOVE, **_COMMON})


def _colour(kind: str, alpha: float = 1.0) -> dict:
    r, g, b = (channel / 255.0 for channel in rgb(kind))
    return {"r": r, "g": g, "b": b, "a": alpha}


def _pose(x: float = 0.0, y: float = 0.0, yaw: float = 0.0, z: float = 0.0) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},
            "orientation": {"x": 0.0, "y": 0.0, "z": float(np.sin(yaw / 2)), "w": float(np.cos(yaw / 2))}}


def _line(points: np.ndarray, kind: str, thickness: float) -> dict:
    return {"type": 0, "pose": _pose(), "thickness": thickness, "scale_invariant": False,
            "points": [{"x": float(x), "y": float(y), "z": 0.05} for x, y in points], "color": _colour(kind)}


class _Frame:
    """Ego-frame points into the log's frame: the map frame given the ego's pose, else unchanged."""

    def __init__(self, pose: tuple[float, float, float] | None):
        self.x, self.y, self.yaw = pose if pose is not None else (0.0, 0.0, 0.0)

    def points(self, xy: np.ndarray) -> np.ndarray:
        return ego_to_world(np.asarray(xy, float).reshape(-1, 2), (self.x, self.y), self.yaw)


class HandoffLog:
    """Writes one tick at a time; `close()` (or leaving a `with` block) finishes the file. The file is
    written under a temporary name and appears whole, so an interrupted run leaves no half log."""

    def __init__(self, path: str | Path):
        from mcap_ros2.writer import Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(self.path.name + ".tmp")
        self._file = open(self._tmp, "wb")
        self._writer = Writer(self._file)
        self._trajectory = self._writer.register_msgdef("autoware_planning_msgs/msg/Trajectory", TRAJECTORY_MSGDEF)
        self._scene = self._writer.register_msgdef("foxglove_msgs/msg/SceneUpdate", SCENE_MSGDEF)
        self.ticks = 0

    def write(self, stamp_s: float, handoff: Trajectory | None, pose: tuple[float, float, float] | None = None,
              raw: np.ndarray | None = None, agents: PredictedAgents | None = None,
              predicted: PredictedAgents | None = None, boundaries: RoadBoundaries | None = None,
              vehicle_size: tuple[float, float] = (5.0, 2.0)) -> None:
        """One tick. Everything but stamp_s is in the ego frame of this tick; pose (x, y, yaw) [m, rad]
        is the ego's pose in the map, when known. handoff: the safety layer's output (None for a
        planner without one: then only the scene is written); raw: the network's or the planner's
        own plan (T, 2); agents: the recorded (true) agents; predicted: the agents the network
        detected."""
        frame = _Frame(pose)
        frame_id = "map" if pose is not None else "base_link"
        ns = int(round(stamp_s * 1e9))
        entities = [self._ego(frame, frame_id, stamp_s, vehicle_size)]
        if handoff is not None:
            shown = handoff.in_map_frame(*pose) if pose is not None else handoff
            self._writer.write_message(TRAJECTORY_TOPIC, self._trajectory,
                                       shown.to_autoware(frame_id=frame_id, stamp_s=stamp_s), log_time=ns,
                                       publish_time=ns, sequence=self.ticks)
            entities.append(self._path("handoff", frame.points(np.stack([handoff.x, handoff.y], -1)), frame_id,
                                       stamp_s, {"status": handoff.status.value, "reasons": ",".join(handoff.reasons)}))
        if raw is not None:
            entities.append(self._path("network_plan", frame.points(np.r_[np.zeros((1, 2)), raw]), frame_id,
                                       stamp_s))
        for kind, group in (("agent_truth", agents), ("agent_predicted", predicted)):
            if group is not None:
                entities.append(self._agents(kind, group, frame, frame_id, stamp_s))
        if boundaries is not None:
            # an edge cut where lanes join holds NaN points: each stretch between cuts is a line
            lines = [_line(frame.points(run), "boundary", 0.15) for line in boundaries.valid_points()
                     for run in clip_polyline_runs(line, np.isfinite(line).all(-1))]
            entities.append(self._entity("road_edges", frame_id, stamp_s, lines=lines))
        self._writer.write_message(SCENE_TOPIC, self._scene, {"deletions": [], "entities": entities}, log_time=ns,
                                   publish_time=ns, sequence=self.ticks)
        self.ticks += 1

    @staticmethod
    def _entity(name: str, frame_id: str, stamp_s: float, metadata: dict | None = None, **primitives) -> dict:
        return {"timestamp": ros_time(stamp_s), "frame_id": frame_id, "id": name, "lifetime": ros_time(0.0),
                "frame_locked": False, "metadata": [{"key": k, "value": str(v)} for k, v in (metadata or {}).items()],
                **primitives}

    def _ego(self, frame: _Frame, frame_id: str, stamp_s: float, size: tuple[float, float]) -> dict:
        cube = {"pose": _pose(frame.x, frame.y, frame.yaw, 0.75), "size": {"x": size[0], "y": size[1], "z": 1.5},
                "color": _colour("ego", 0.8)}
        return self._entity("ego", frame_id, stamp_s, cubes=[cube])

    def _path(self, kind: str, points: np.ndarray, frame_id: str, stamp_s: float, metadata: dict | None = None) -> dict:
        return self._entity(kind, frame_id, stamp_s, metadata, lines=[_line(points, kind, 0.3)])

    def _agents(self, kind: str, agents: PredictedAgents, frame: _Frame, frame_id: str, stamp_s: float) -> dict:
        cubes, lines = [], []
        for a in range(agents.count):
            box = agents.boxes[a]
            centre = frame.points(box[[BoxColumn.X, BoxColumn.Y]])[0]
            cubes.append({"pose": _pose(*centre, box[BoxColumn.YAW] + frame.yaw, 0.75),
                          "size": {"x": float(box[BoxColumn.LENGTH]), "y": float(box[BoxColumn.WIDTH]), "z": 1.5},
                          "color": _colour(kind, 0.6)})
            if agents.futures.shape[1]:  # the agent's most likely forecast
                best = agents.futures[a, int(np.argmax(agents.mode_probs[a])), :, :2]
                lines.append(_line(frame.points(np.r_[box[None, :2], best]), kind, 0.12))
        return self._entity(kind, frame_id, stamp_s, cubes=cubes, lines=lines)

    def close(self) -> Path:
        if self._file.closed:
            return self.path
        self._writer.finish()
        self._file.close()
        os.replace(self._tmp, self.path)
        return self.path

    def __enter__(self) -> "HandoffLog":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        else:  # an interrupted run: no file rather than half a file
            self._file.close()
            self._tmp.unlink(missing_ok=True)


def read_log(path: str | Path) -> list[tuple[str, int, object]]:
    """(topic, log time [ns], decoded message) of every message of a log, in time order."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        return [(channel.topic, message.log_time, decoded)
                for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True)]
