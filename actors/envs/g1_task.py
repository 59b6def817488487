"""The place-and-pick loop of `dexray/G1PlacePick-v0`: where things go, the stages and when they end.

Geometry (decided here; the digest leaves it open). Each table has a frame at the middle of its front
edge on its top: u points into the table, v to the left of a robot facing it, w up. Each table holds two
*spots* at u = `spot_depth`, v = ±`spot_spacing`/2; on table b the left spot lies on the tray (which the
env moves there). Three objects circulate: one in the robot's right hand and one standing on a spot of
each table, so at every visit one spot is free (the *place* spot) and the other is occupied (the *grasp*
spot). A visit places the held object on the free spot and picks up the other one, which then travels
to the other table; the loop can run for ever without re-stocking. Every reach is made from a *stand
pose* in front of the spot (`stand_offset` in the table frame): the right hand works 0.32 m ahead and
0.17 m to the right of the pelvis, where the default WBC's reach was checked (tests/test_g1_wbc.py), so
between placing and grasping the robot side-steps by the spot spacing.

One cycle (VIRAL's five steps):

====  =========  =====================================================================================
id    stage      ends when (thresholds in `StageThresholds`)
====  =========  =====================================================================================
0     walk       pelvis at the stand pose of the place spot (xy and yaw), nearly at rest
1     preplace   held object above the place target (within `preplace_tol`)
2     place      object resting on the target, the hand off it (no contact, palm clear)
3     grasp      the other object lifted `lift_height` above its resting height and held by the hand
4     turn       facing the other table, object still held → the cycle is complete, walk again
====  =========  =====================================================================================

A fresh start (not a demonstration snapshot) begins at the origin with an empty hand and a *bootstrap*
visit to table a (walk → grasp → turn, no placing: table a then starts with objects on both spots);
bootstrap visits are not counted as cycles. Failures end the episode: a circulating object on the floor
or knocked over, the held object out of the hand after the grasp, the robot tilted or sagging, or a stage
running past its time limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

WALK, PREPLACE, PLACE, GRASP, TURN = range(5)
STAGES = ("walk", "preplace", "place", "grasp", "turn")
N_STAGES = len(STAGES)
TRAY_SURFACE = 0.012  # the tray's base top above the table (scene.TRAY_HALF[2] · 2)


@dataclass(frozen=True)
class TaskGeometry:
    """Spot layout and reach offsets (metres, radians); see the module docstring."""

    spot_depth: float = 0.13
    spot_spacing: float = 0.25
    tray_spot_depth: float = 0.15
    stand_offset: tuple[float, float] = (-0.32, 0.17)  # pelvis relative to the spot, table frame (u, v)
    lift_height: float = 0.10  # above the object's resting height
    preplace_height: float = 0.08  # held object's centre above the place target before lowering
    carry_clearance: float = 0.10  # object bottom above the higher table while carrying


@dataclass(frozen=True)
class StageThresholds:
    """Stage-transition conditions and limits (the digest leaves them open; chosen for this scene)."""

    stand_xy: float = 0.06  # m
    stand_yaw: float = 0.12  # rad
    stand_speed: float = 0.12  # m/s
    preplace_tol: float = 0.04  # m
    place_xy: float = 0.03  # m, object centre to target
    place_z: float = 0.015  # m, above its resting height at most
    place_speed: float = 0.05  # m/s
    release_clearance: float = 0.075  # m, palm site to object centre
    lift_tol: float = 0.02  # m: lifted at least lift_height − lift_tol
    held_distance: float = 0.09  # m, palm to object centre while held
    turn_yaw: float = 0.15  # rad
    stage_seconds: tuple[float, ...] = (12.0, 6.0, 8.0, 14.0, 9.0)  # time limit of each stage
    tilt_limit: float = 0.6  # rad, pelvis
    min_pelvis_height: float = 0.5  # m
    knocked_tilt: float = 0.8  # rad, a standing object tilted this far is knocked over


@dataclass
class TaskState:
    """What the stage machine tracks beyond the physics (stored in RSI snapshots, see `to_vector`).

    Objects are referred to by *slot* (0–2, the circulating objects of the episode). At each visit
    `place_spot` is the visited table's free spot (-1 on a bootstrap visit) and `grasp_spot` the
    occupied one; both are fixed when the visit starts.
    """

    stage: int = WALK
    table: int = 0  # the table being visited (0 = a, 1 = b)
    place_spot: int = -1
    grasp_spot: int = 1
    occupant: np.ndarray = field(default_factory=lambda: np.full((2, 2), -1))  # [table, spot] → slot
    held: int = -1  # object slot in the hand, -1 = none
    bootstrap: bool = True  # this visit only picks (fresh start)
    stage_time: float = 0.0
    cycle_time: float = 0.0

    VECTOR_SIZE = 13

    def to_vector(self) -> np.ndarray:
        return np.array(
            [
                self.stage,
                self.table,
                self.place_spot,
                self.grasp_spot,
                *self.occupant.reshape(-1),
                self.held,
                float(self.bootstrap),
                self.stage_time,
                self.cycle_time,
                0.0,  # reserved
            ],
            dtype=np.float64,
        )

    @classmethod
    def from_vector(cls, v: np.ndarray) -> TaskState:
        v = np.asarray(v, dtype=np.float64)
        return cls(
            stage=int(v[0]),
            table=int(v[1]),
            place_spot=int(v[2]),
            grasp_spot=int(v[3]),
            occupant=np.rint(v[4:8]).reshape(2, 2).astype(int),
            held=int(v[8]),
            bootstrap=bool(v[9] > 0.5),
            stage_time=float(v[10]),
            cycle_time=float(v[11]),
        )

    def copy(self) -> TaskState:
        return TaskState.from_vector(self.to_vector())

    # -- roles ------------------------------------------------------------------------------------
    def grasp_object(self) -> int:
        """Slot of the object to pick up at this visit (-1 once it is in the hand)."""
        return int(self.occupant[self.table, self.grasp_spot]) if self.grasp_spot >= 0 else -1

    def other_object(self) -> int:
        """The third circulating object (on the other table, or the one placed at this visit)."""
        rest = [k for k in range(3) if k not in (self.held, self.grasp_object())]
        return rest[0] if rest else -1

    # -- transitions ------------------------------------------------------------------------------
    def after_walk(self) -> None:
        self._enter(GRASP if self.place_spot < 0 else PREPLACE)

    def after_place(self) -> None:
        self.occupant[self.table, self.place_spot] = self.held
        self.held = -1
        self._enter(GRASP)

    def after_grasp(self) -> None:
        self.held = int(self.occupant[self.table, self.grasp_spot])
        self.occupant[self.table, self.grasp_spot] = -1
        self._enter(TURN)

    def after_turn(self) -> bool:
        """Start the visit of the other table; True when a counted (non-bootstrap) cycle completed."""
        counted = not self.bootstrap
        self.table = 1 - self.table
        occ = self.occupant[self.table]
        free = np.flatnonzero(occ < 0)
        self.place_spot = int(free[0]) if free.size else -1
        self.grasp_spot = 1 - self.place_spot if self.place_spot >= 0 else int(np.flatnonzero(occ >= 0)[0])
        self.bootstrap = False
        self.cycle_time = 0.0
        self._enter(WALK)
        return counted

    def _enter(self, stage: int) -> None:
        self.stage = stage
        self.stage_time = 0.0


def table_frame(front_x: float, inward: float, height: float) -> tuple[np.ndarray, float]:
    """Origin (front-edge centre on the top) and yaw of a table's frame in the world."""
    return np.array([front_x, 0.0, height]), 0.0 if inward > 0 else math.pi


def to_world(origin: np.ndarray, yaw: float, uvw) -> np.ndarray:
    """Table-frame point(s) (u, v, w) → world."""
    uvw = np.asarray(uvw, dtype=np.float64)
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.empty_like(uvw)
    out[..., 0] = origin[0] + c * uvw[..., 0] - s * uvw[..., 1]
    out[..., 1] = origin[1] + s * uvw[..., 0] + c * uvw[..., 1]
    out[..., 2] = origin[2] + uvw[..., 2]
    return out


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


class TaskLayout:
    """World positions of spots, stand poses and targets for one episode's table heights."""

    def __init__(self, geom: TaskGeometry, front_x: tuple[float, float], heights: tuple[float, float]):
        self.g = geom
        self.front_x = front_x
        self.heights = tuple(float(h) for h in heights)
        inward = (1.0, -1.0)
        self.frames = [table_frame(front_x[i], inward[i], self.heights[i]) for i in range(2)]
        half = geom.spot_spacing / 2
        # spot 0 = left (v > 0), spot 1 = right; table b's left spot lies on the tray
        self.spot_uv = np.array(
            [
                [[geom.spot_depth, half], [geom.spot_depth, -half]],
                [[geom.tray_spot_depth, half], [geom.spot_depth, -half]],
            ]
        )
        self.surface = np.array([[0.0, 0.0], [TRAY_SURFACE, 0.0]])  # spot surface above the table top

    def table_yaw(self, table: int) -> float:
        return self.frames[table][1]

    def spot_world(self, table: int, spot: int, w: float = 0.0) -> np.ndarray:
        origin, yaw = self.frames[table]
        u, v = self.spot_uv[table, spot]
        return to_world(origin, yaw, [u, v, self.surface[table, spot] + w])

    def tray_pose(self) -> tuple[np.ndarray, float]:
        """Centre (base mid-plane) and yaw of the tray under table b's left spot."""
        origin, yaw = self.frames[1]
        u, v = self.spot_uv[1, 0]
        return to_world(origin, yaw, [u, v, TRAY_SURFACE / 2]), yaw

    def stand_pose(self, table: int, spot: int) -> tuple[np.ndarray, float]:
        """Pelvis xy and yaw from which the right hand works at `spot` of `table`."""
        origin, yaw = self.frames[table]
        u, v = self.spot_uv[table, spot]
        du, dv = self.g.stand_offset
        return to_world(origin, yaw, [u + du, v + dv, 0.0])[:2], yaw

    def object_rest_z(self, table: int, spot: int, base_height: float) -> float:
        return float(self.spot_world(table, spot)[2] + base_height)

    def carry_height(self, base_height: float) -> float:
        """Object-centre height that clears the higher table while carrying."""
        return max(self.heights) + TRAY_SURFACE + self.g.carry_clearance + base_height


def stage_one_hot(stage: int) -> np.ndarray:
    out = np.zeros(N_STAGES, dtype=np.float32)
    out[stage] = 1.0
    return out
