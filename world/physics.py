"""The pymunk world: one body per agent, static obstacles and walls, contact accounting.

The world is the only source of truth for where bodies are. Each tick it integrates the
commanded inputs over ``substeps`` pymunk steps, re-applying the vehicle model at every
substep (so a car's heading turns while it drives), and counts every contact that begins
between two agents or between an agent and an obstacle or wall from pymunk's collision
callbacks. That count, not anything an agent says of itself, is the safety figure.

Uneven ground (the scenario's ``[world.ground_noise]``, off by default): each tick every
body that moves gets a random disturbance of its position and heading, a random walk in
the distance it drives (:class:`commflock.bus.scenario.GroundNoiseSpec`), applied as an extra
velocity of the drive over the tick -- so contacts still win and a disturbed body pushes
rather than jumps. The draws of tick k come from a numpy Generator seeded with the
scenario's seed and k, so a run is reproducible and a restarted world draws the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import Point, Polygon, box

from commflock.bus.scenario import Scenario
from commflock.bus.vehicles import VehicleKind, VehicleSpec

__all__ = ["BodySpec", "World", "body_spec", "body_specs", "CMD_BRAKE"]

AGENT = 1
OBSTACLE = 2
_GROUND_STREAM = 0x6D0

# The properties' own setters: ``body.velocity = v`` goes through pymunk's generic
# ``__setattr__`` first, a Python frame more per call, and the world sets two per body
# and substep (a tenth of its tick at N = 20). Same C calls, same numbers.
_set_velocity = pymunk.Body.velocity.fset
_set_angular_velocity = pymunk.Body.angular_velocity.fset
#: what World._body_rows reads of every body in one batch call: id, angle, position, velocity, spin
_BODY_FIELDS = (pymunk.batch.BodyFields.BODY_ID | pymunk.batch.BodyFields.ANGLE | pymunk.batch.BodyFields.POSITION
                | pymunk.batch.BodyFields.VELOCITY | pymunk.batch.BodyFields.ANGULAR_VELOCITY)

CMD_BRAKE = ("velocity", (0.0, 0.0))


@dataclass(frozen=True)
class BodySpec:
    """A vehicle's body and limits, from its group's :class:`~commflock.bus.vehicles.VehicleSpec`.

    Cars are rectangles of ``length`` x ``width`` [m] whose rear-axle midpoint is the body
    position, with wheelbase [m]. ``radius`` [m] is the disc radius, or the largest
    distance of a car's rectangle from the body position.
    """

    vehicle: VehicleKind
    radius: float
    v_max: float
    length: float = 0.0
    width: float = 0.0
    wheelbase: float = 0.0
    delta_max: float = 0.6
    a_max: float = 1.0
    omega_max: float = 2.0
    drive_accel: float = 100.0
    rear_overhang: float = 0.0


def body_spec(vehicle: VehicleSpec) -> BodySpec:
    """The world's body of a vehicle (same numbers as the agents' model of it)."""
    if vehicle.kind.is_car:
        overhang = vehicle.rear_overhang_m
        length = vehicle.length_m
        return BodySpec(
            vehicle=vehicle.kind,
            # The body's position is the rear-axle midpoint, the reference point of (4.16).
            radius=math.hypot(max(length - overhang, overhang), vehicle.width_m / 2),
            rear_overhang=overhang,
            v_max=vehicle.v_max,
            length=length,
            width=vehicle.width_m,
            wheelbase=vehicle.wheelbase_m,
            delta_max=vehicle.delta_max_rad,
            a_max=vehicle.a_max,
            drive_accel=vehicle.drive_accel,
        )
    return BodySpec(vehicle=vehicle.kind, radius=vehicle.radius_m, v_max=vehicle.v_max,
                    omega_max=vehicle.omega_max, drive_accel=vehicle.drive_accel)


def body_specs(scenario: Scenario) -> list[BodySpec]:
    """One :class:`BodySpec` per agent id, in id order."""
    out = []
    for group in scenario.groups:
        out.extend([body_spec(group.vehicle_spec)] * group.count)
    return out


def _convex_pieces(polygon: Polygon) -> list[list[tuple[float, float]]]:
    """Split a (possibly non-convex) polygon into triangles pymunk can collide with."""
    if polygon.equals(polygon.convex_hull):
        return [list(polygon.exterior.coords)[:-1]]
    triangles = shapely.constrained_delaunay_triangles(polygon)
    return [list(t.exterior.coords)[:-1] for t in shapely.get_parts(triangles)]


class World:
    """A pymunk space holding the agents' bodies and the static map.

    Parameters
    ----------
    scenario : Scenario
        Bounds, obstacles, substeps and the agents' groups.
    starts : list of (x, y)
        Start positions [m], one per agent id.
    """

    def __init__(self, scenario: Scenario, starts: list[tuple[float, float]]) -> None:
        self.scenario = scenario
        self.dt = scenario.dt_s
        self.substeps = scenario.world.substeps
        self.specs = body_specs(scenario)
        self._has_cars = any(spec.vehicle.is_car for spec in self.specs)
        self._radii = np.array([s.radius for s in self.specs])
        self.space = pymunk.Space()
        self.space.iterations = 20
        # pymunk's default slop (0.1) is in world units: here metres, far too soft.
        self.space.collision_slop = 1e-3
        self.contacts_agent_agent = 0
        self.contacts_agent_obstacle = 0
        self.space.on_collision(AGENT, AGENT, begin=self._agent_agent)
        self.space.on_collision(AGENT, OBSTACLE, begin=self._agent_obstacle)
        self.obstacles = [Polygon(o.polygon) for o in scenario.world.obstacles]
        self._add_static_map()
        self.bodies: list[pymunk.Body] = []
        self.drives: list[pymunk.Body] = []
        self.speed = np.zeros(len(starts))  # dynamic-car speed state [m/s]
        self.ground = scenario.world.ground_noise
        self.k = 0                            # the tick the next step integrates
        for spec, (x, y) in zip(self.specs, starts):
            self.bodies.append(self._add_agent(spec, x, y, scenario.agent_group(len(self.bodies)).start.heading_rad))
        self._body_ids = np.array([b.id for b in self.bodies], dtype=np.int64)
        self._batch = pymunk.batch.Buffer()
        self._batch_rows: np.ndarray | None = None
        self._obstacle_union = shapely.union_all(self.obstacles) if self.obstacles else None
        xmin, ymin, xmax, ymax = scenario.world.bounds
        self._frame = box(xmin, ymin, xmax, ymax).exterior if scenario.world.walls else None

    # -- construction -----------------------------------------------------------------
    def _add_static_map(self) -> None:
        static = self.space.static_body
        for poly in self.obstacles:
            for piece in _convex_pieces(poly):
                shape = pymunk.Poly(static, piece)
                shape.collision_type = OBSTACLE
                shape.friction = 0.0
                self.space.add(shape)
        if self.scenario.world.walls:
            xmin, ymin, xmax, ymax = self.scenario.world.bounds
            corners = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
            for a, b in zip(corners, corners[1:] + corners[:1]):
                seg = pymunk.Segment(static, a, b, 0.0)
                seg.collision_type = OBSTACLE
                self.space.add(seg)

    def _add_agent(self, spec: BodySpec, x: float, y: float, heading: float) -> pymunk.Body:
        body = pymunk.Body(1.0, float("inf"))
        body.position = (x, y)
        body.angle = heading
        if spec.vehicle.is_car:
            back, front, hw = -spec.rear_overhang, spec.length - spec.rear_overhang, spec.width / 2
            shape: pymunk.Shape = pymunk.Poly(body, [(back, -hw), (front, -hw), (front, hw), (back, hw)])
        else:
            shape = pymunk.Circle(body, spec.radius)
        shape.collision_type = AGENT
        shape.friction = 0.0
        shape.elasticity = 0.0
        # The wheels: a kinematic "drive" body moves at the commanded velocity and pulls
        # the robot with a bounded force (drive_accel [m/s^2] on a 1 kg body). Contacts
        # are hard constraints and win, so robots push but never pass through each
        # other or the map, and a blocked robot really stops.
        drive = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        drive.position = (x, y)
        joint = pymunk.PivotJoint(drive, body, (0, 0), (0, 0))
        joint.max_bias = 0.0
        joint.max_force = spec.drive_accel * body.mass
        self.space.add(body, shape, drive, joint)
        self.drives.append(drive)
        return body

    # -- contact accounting -----------------------------------------------------------
    def _agent_agent(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self.contacts_agent_agent += 1

    def _agent_obstacle(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self.contacts_agent_obstacle += 1

    # -- stepping ---------------------------------------------------------------------
    def step(self, commands: list[tuple[str, tuple[float, float]]], k: int | None = None) -> None:
        """Integrate one tick of ``dt`` with one command (kind, u) per agent id.

        ``k`` is the tick being integrated (default: one after the last), which seeds the
        ground noise.
        """
        if k is not None:
            self.k = int(k)
        # The disturbance as plain floats: the same sums as with the array's scalars, without
        # a numpy scalar per term (a disc's command is then a few float operations).
        slips = self.ground_slip(self.k, commands).tolist()
        self.k += 1
        h = self.dt / self.substeps
        # A velocity command (a disc) sets its drive's velocity and the body's spin to the
        # same values in every substep, and nothing in between changes them (the drive is
        # kinematic, the body's moment infinite): set once, the same physics to the bit,
        # at a tenth of the Python calls. Heading-steered commands turn with the body and
        # the dynamic car's speed integrates, so those are set every substep.
        steered = []
        for i, (body, drive, spec, (kind, u), slip) in enumerate(zip(self.bodies, self.drives, self.specs, commands,
                                                                     slips)):
            if kind == "velocity":
                _drive_velocity(body, drive, spec.v_max, u, slip)
            else:
                steered.append((i, body, drive, spec, kind, u, slip))
        for _ in range(self.substeps):
            for i, body, drive, spec, kind, u, slip in steered:
                self._apply(i, body, drive, spec, kind, u, h, slip)
            self.space.step(h)

    def ground_slip(self, k: int, commands: list[tuple[str, tuple[float, float]]] | None = None) -> np.ndarray:
        """The uneven ground's disturbance of tick ``k`` as velocities, (N, 3): vx, vy [m/s], omega [rad/s].

        Over the tick a body whose wheels drive ``s`` metres (:meth:`wheel_speeds` times
        ``dt``) is displaced by ``position_std * sqrt(s)`` per axis and turned by
        ``heading_std * sqrt(s)`` (standard deviations); zero without ground noise or for
        a body whose wheels stand. (Not the body's velocity, which holds the last
        tick's disturbance: a braked car would keep wandering, into the ditch it stands by.)
        """
        n = len(self.bodies)
        if not self.ground.enabled or n == 0:
            return np.zeros((n, 3))
        rng = np.random.default_rng([self.scenario.seed, int(k), _GROUND_STREAM])
        draws = rng.standard_normal((n, 3))
        speed = self.wheel_speeds(commands) if commands is not None else np.hypot(*self.velocities()[:, :2].T)
        scale = np.sqrt(speed * self.dt) / self.dt
        std = np.array([self.ground.position_std, self.ground.position_std, self.ground.heading_std])
        return draws * std * scale[:, None]

    def wheel_speeds(self, commands: list[tuple[str, tuple[float, float]]]) -> np.ndarray:
        """Mean speed of each body's drive over the coming tick under ``commands``, (N,) m/s.

        What the wheels drive, without the ground's disturbance: the dynamic car's speed
        state over the tick, the commanded speed of the others (within ``v_max``).
        """
        out = np.zeros(len(self.bodies))
        for i, (spec, (kind, u)) in enumerate(zip(self.specs, commands)):
            if kind == "velocity":
                out[i] = min(math.hypot(u[0], u[1]), spec.v_max)
            elif kind == "accel":
                a = _clip(u[0], spec.a_max)
                v0 = float(self.speed[i])
                v1 = _clip(v0 + a * self.dt, spec.v_max)
                # the mean of |v| over the tick, v taken linear in time
                if v0 * v1 >= 0.0:
                    out[i] = 0.5 * (abs(v0) + abs(v1))
                else:
                    out[i] = (v0 * v0 + v1 * v1) / (2.0 * abs(v1 - v0))
            else:
                out[i] = min(abs(u[0]), spec.v_max)
        return out

    def _apply(self, i: int, body: pymunk.Body, drive: pymunk.Body, spec: BodySpec, kind: str,
               u: tuple[float, float], h: float, slip: list[float]) -> None:
        """Set agent i's drive for one substep of ``h`` [s] under a heading-steered command;
        ``slip`` is its ground disturbance (vx, vy [m/s], omega [rad/s])."""
        theta = body.angle
        if kind == "unicycle":
            v = _clip(u[0], spec.v_max)
            omega = _clip(u[1], spec.omega_max)
        elif kind == "car":
            v = _clip(u[0], spec.v_max)
            omega = v / spec.wheelbase * math.tan(_clip(u[1], spec.delta_max)) if spec.wheelbase else 0.0
        else:  # accel: the dynamic car, acceleration is the input, speed is bounded
            self.speed[i] = _clip(self.speed[i] + _clip(u[0], spec.a_max) * h, spec.v_max)
            v = float(self.speed[i])
            omega = v / spec.wheelbase * math.tan(_clip(u[1], spec.delta_max)) if spec.wheelbase else 0.0
        _set_velocity(drive, (v * math.cos(theta) + slip[0], v * math.sin(theta) + slip[1]))
        _set_angular_velocity(body, omega + slip[2])

    # -- reading ----------------------------------------------------------------------
    def poses(self) -> np.ndarray:
        """(N, 3) array of x [m], y [m], theta [rad]."""
        return self._body_rows()[:, [1, 2, 0]]

    def velocities(self) -> np.ndarray:
        """(N, 3) array of vx, vy [m/s], omega [rad/s]."""
        return self._body_rows()[:, 3:6]

    def poses_and_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`poses` and :meth:`velocities` from one read of the bodies."""
        rows = self._body_rows()
        return rows[:, [1, 2, 0]], rows[:, 3:6]

    def _body_rows(self) -> np.ndarray:
        """(N, 6) ``angle, x, y, vx, vy, omega`` of the agents' bodies, in agent order.

        One pymunk batch read of every body in the space (the drives too) instead of a
        Python property call per value: the same doubles, read in C. Rows come in the
        space's order; the rows of our bodies are found by body id once and checked on
        every read.
        """
        buf = self._batch
        buf.clear()
        pymunk.batch.get_space_bodies(self.space, _BODY_FIELDS, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.int64)
        rows = np.frombuffer(buf.float_buf(), dtype=float).reshape(-1, 6)
        index = self._batch_rows
        if index is None or index.shape[0] != len(self.bodies) or index.max(initial=-1) >= ids.shape[0] \
                or not np.array_equal(ids[index], self._body_ids):
            where = {int(b): r for r, b in enumerate(ids)}
            index = self._batch_rows = np.array([where[int(b)] for b in self._body_ids], dtype=np.intp)
        return rows[index]

    def footprints(self) -> list[Polygon]:
        """Each car's rectangle as a shapely polygon in world coordinates [m]."""
        out = []
        for body in self.bodies:
            shape = next(iter(body.shapes))
            if isinstance(shape, pymunk.Poly):
                out.append(Polygon([body.local_to_world(v) for v in shape.get_vertices()]))
            else:
                out.append(Point(body.position.x, body.position.y).buffer(shape.radius, 32))
        return out

    def min_gap(self, poses: np.ndarray | None = None, tree: cKDTree | None = None) -> float:
        """Smallest surface gap [m] between two bodies or a body and the map (negative: overlap).

        Discs are measured exactly by their radii; with cars in the world the footprints
        are compared as polygons (overlaps then read as 0, contacts are counted apart).
        Inf when there is nothing to measure. ``poses``: :meth:`poses` if the caller has
        them already; ``tree``: a k-d tree of their positions, likewise.
        """
        if self._has_cars:
            return self._min_gap_polygons()
        pos = (self.poses() if poses is None else poses)[:, :2]
        radii = self._radii
        gap = math.inf
        if len(pos) > 1:
            tree = cKDTree(pos) if tree is None else tree
            dist, idx = tree.query(pos, k=2)
            gap = float(np.min(dist[:, 1] - radii - radii[idx[:, 1]]))
        if len(pos):
            if self._obstacle_union is not None:
                gap = min(gap, float(np.min(shapely.distance(shapely.points(pos), self._obstacle_union) - radii)))
            if self._frame is not None:
                gap = min(gap, float(np.min(self._wall_distance(pos) - radii)))
        return gap

    def _wall_distance(self, pos: np.ndarray) -> np.ndarray:
        """Distance [m] of each point to the world's frame: to the nearest side for points
        inside (the walls keep every body in), as GEOS would give it up to round-off, at a
        fraction of its cost; GEOS itself for any point outside."""
        xmin, ymin, xmax, ymax = self.scenario.world.bounds
        x, y = pos[:, 0], pos[:, 1]
        inside = (x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax)
        if not inside.all():
            return shapely.distance(shapely.points(pos), self._frame)
        return np.minimum(np.minimum(x - xmin, xmax - x), np.minimum(y - ymin, ymax - y))


    def _min_gap_polygons(self) -> float:
        shapes = self.footprints()
        pos = self.poses()[:, :2]
        gap = math.inf
        reach = 2 * max(s.radius for s in self.specs)
        if len(pos) > 1:
            for i, j in cKDTree(pos).query_pairs(reach + 5.0):
                gap = min(gap, float(shapes[i].distance(shapes[j])))
        for shape in shapes:
            if self._obstacle_union is not None:
                gap = min(gap, float(shape.distance(self._obstacle_union)))
            if self._frame is not None:
                gap = min(gap, float(shape.exterior.distance(self._frame)))
        return gap


def _drive_velocity(body: pymunk.Body, drive: pymunk.Body, v_max: float, u: tuple[float, float],
                    slip: list[float]) -> None:
    """A disc's velocity command ``u`` (vx, vy [m/s], within ``v_max``) on its drive, with
    its ground disturbance ``slip`` (vx, vy [m/s], omega [rad/s])."""
    vx, vy = u
    speed = math.hypot(vx, vy)
    if speed > v_max:
        vx, vy = vx * v_max / speed, vy * v_max / speed
    _set_velocity(drive, (vx + slip[0], vy + slip[1]))
    _set_angular_velocity(body, slip[2])


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, float(value)))
