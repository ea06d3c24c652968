"""``unicycle``: a TurtleBot3-like continuing navigation task (no ROS needed).

The robot is a unicycle ``ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω`` in the 4 × 4 m arena of the ROBOTIS
TurtleBot3 machine-learning example (walls at ±2 m; optionally the four cylinders of its
"stage 2" at (±0.6, ±0.6)). The action is the angular velocity ω ∈ [−1.5, 1.5] rad/s with the
linear speed fixed at 0.15 m/s (as in that example), or (ω, v) with v ∈ [0, 0.22] m/s.

State, one row per experiment, float64 ``(B, 6)``::

    x, y [m], theta [rad] (wrapped to (−π, π]), goal_x, goal_y [m], goal_d0 [m]

``goal_d0`` is the distance to the goal when it was spawned (or when the robot was last put back
at the start pose): the ROBOTIS reward divides by it.

One step (dt = 0.1 s) holds (v, ω) constant and integrates the unicycle exactly::

    h = ω dt / 2,   θ' = θ + ω dt,
    x' = x + v dt sinc(h) cos(θ + h),   y' = y + v dt sinc(h) sin(θ + h)

(the closed form x' = x + (v/ω)(sin(θ + ω dt) − sin θ), written so that ω → 0 is exact too).
Then, on the new pose:

- collision: closer than ``collision_distance`` (0.13 m) to a wall or an obstacle's surface; the
  robot is put back at the start pose (the goal stays, ``goal_d0`` is re-measured);
- goal: otherwise, within ``goal_radius`` (0.2 m) of the goal. The task is continuing: the next
  goal is drawn from the experiment's own generator (role PLANT_EVENTS, see :meth:`bind_rngs`),
  uniformly among the points of a 0.1 m grid on [−1.2, 1.2]² that are at least
  ``goal_min_distance`` from the robot and from the start pose (never within reach) and whose
  ``goal_radius`` disk keeps ``collision_distance`` from every obstacle (never inside one).

:meth:`step_events` returns the next state and the events ``goal`` and ``collision`` (0/1 per
row). :meth:`step` is its pure, RNG-free part (the contract's ``step``): the same next state on
every row without a goal event; on a goal row the pose is the same but the goal is left where it
was (only :meth:`step_events` draws a new one).

Observations (:meth:`observe`): the distance and the bearing (robot frame, (−π, π]) to the goal;
with obstacles also the minimum range in each of ``laser_sectors`` equal sectors of a simulated
360° laser scan of ``laser_rays`` rays (walls and cylinders, clipped at ``laser_max_range``;
sector 0 is centred straight ahead, sectors go counter-clockwise).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from bench import draws, kernels
from bench.errors import ConfigError, ContractError
from bench.types import ArenaScene, ArraySpec, wrap_angle_kernel

STAGE2_OBSTACLES = ((0.6, 0.6), (-0.6, 0.6), (-0.6, -0.6), (0.6, -0.6))
ROBOT_RADIUS = 0.105
"""The TurtleBot3 burger's footprint radius [m] (drawn only)."""


@dataclass(frozen=True)
class UnicycleConfig:
    dt: float = 0.1
    """Sampling period [s]."""
    control: Literal["omega", "omega_v"] = "omega"
    """Actions: ω only (v fixed at ``v``, the ROBOTIS example) or (ω, v)."""
    omega_max: float = 1.5
    """|ω| bound [rad/s] (the ROBOTIS example's max_angular_vel)."""
    v: float = 0.15
    """Fixed linear speed [m/s] when control = "omega" (the ROBOTIS example)."""
    v_max: float = 0.22
    """Upper bound of v [m/s] when control = "omega_v" (TurtleBot3 burger)."""
    arena: float = 4.0
    """Side of the square arena [m]; walls at ±arena/2."""
    obstacles: bool = False
    """The four cylinders of ROBOTIS stage 2 at (±0.6, ±0.6), and the laser observations."""
    obstacle_radius: float = 0.15
    """Cylinder radius [m]."""
    collision_distance: float = 0.13
    """Collision when closer than this to a wall or an obstacle's surface [m]."""
    goal_radius: float = 0.2
    """Goal reached within this distance [m]."""
    goal_range: float = 1.2
    """Goals lie on a grid in [−goal_range, goal_range]² [m]."""
    goal_grid: float = 0.1
    """Spacing of the goal grid [m]."""
    goal_min_distance: float = 0.4
    """A new goal is at least this far from the robot and from the start pose [m]."""
    start: tuple[float, ...] = (0.0, 0.0, 0.0)
    """Start pose (x, y, θ): the initial pose and where a collision puts the robot back."""
    laser_sectors: int = 4
    """Sectors of the laser scan (observed with obstacles only)."""
    laser_rays: int = 24
    """Rays of the 360° scan (the ROBOTIS example keeps 24 of the LDS's 360)."""
    laser_max_range: float = 3.5
    """Range of the laser [m] (LDS-01)."""

    def __post_init__(self) -> None:
        def bad(problem: str, fix: str) -> None:
            raise ConfigError(f"plant unicycle: {problem}", fix)

        for name in ("dt", "omega_max", "arena", "goal_radius", "goal_grid", "v_max",
                     "laser_max_range"):
            if getattr(self, name) <= 0:
                bad(f"{name} must be > 0, got {getattr(self, name)}", f"set a positive {name}")
        if self.v < 0 or self.collision_distance < 0 or self.obstacle_radius < 0:
            bad("v, collision_distance and obstacle_radius must be >= 0", "use >= 0")
        if self.goal_min_distance <= self.goal_radius:
            bad("goal_min_distance must exceed goal_radius (a new goal must not be reached "
                "at once)", f"set goal_min_distance > {self.goal_radius}")
        half = self.arena / 2
        if self.goal_range + self.goal_radius + self.collision_distance >= half:
            bad("goals must be reachable without touching a wall", "shrink goal_range")
        if len(self.start) != 3:
            bad(f"start must be (x, y, theta), got {self.start}", "give three numbers")
        sx, sy, _ = self.start
        if max(abs(sx), abs(sy)) >= half - self.collision_distance:
            bad(f"start pose {self.start} collides with a wall", "move it inside the arena")
        if self.obstacles:
            for ox, oy in STAGE2_OBSTACLES:
                if math.hypot(sx - ox, sy - oy) < self.obstacle_radius + self.collision_distance:
                    bad(f"start pose {self.start} collides with an obstacle", "move it")
        if self.laser_sectors < 1 or self.laser_rays < self.laser_sectors or \
                self.laser_rays % self.laser_sectors:
            bad("laser_rays must be a positive multiple of laser_sectors", "e.g. 24 and 4")


class Unicycle:
    """Batched TurtleBot3-like navigation plant (see the module docstring)."""

    Config = UnicycleConfig
    VERSION = "2"
    event_names = ("goal", "collision")

    def __init__(self, config: UnicycleConfig) -> None:
        c = self.config = config
        self.dt = float(c.dt)
        half = c.arena / 2
        self._half = half
        g = c.goal_range
        d_max = math.sqrt(2.0) * (half - c.collision_distance + g)
        self.state_spec = ArraySpec(
            names=("x", "y", "theta", "goal_x", "goal_y", "goal_d0"),
            units=("m", "m", "rad", "m", "m", "m"),
            low=(-half, -half, -np.pi, -g, -g, 0.0), high=(half, half, np.pi, g, g, d_max),
            wrap=(False, False, True, False, False, False))
        if c.control == "omega":
            self.action_spec = ArraySpec(names=("omega",), units=("rad/s",),
                                         low=(-c.omega_max,), high=(c.omega_max,))
        else:
            self.action_spec = ArraySpec(names=("omega", "v"), units=("rad/s", "m/s"),
                                         low=(-c.omega_max, 0.0), high=(c.omega_max, c.v_max))
        names, units, low, high, wrap = ["distance", "bearing"], ["m", "rad"], [0.0, -np.pi], \
            [d_max, np.pi], [False, True]
        self._obstacles = np.asarray(STAGE2_OBSTACLES if c.obstacles else (),
                                     dtype=np.float64).reshape(-1, 2)
        self._sectors = c.laser_sectors if c.obstacles else 0
        for k in range(self._sectors):
            names.append(f"laser_{k}")
            units.append("m")
            low.append(0.0)
            high.append(c.laser_max_range)
            wrap.append(False)
        self.observation_spec = ArraySpec(names=tuple(names), units=tuple(units),
                                          low=tuple(low), high=tuple(high), wrap=tuple(wrap))
        n_grid = int(round(2 * g / c.goal_grid)) + 1
        self._grid = -g + c.goal_grid * np.arange(n_grid)
        self._start = np.asarray(c.start, dtype=np.float64)
        # Goal-grid points clear of the obstacles (the start-pose rule is in _valid).
        gx, gy = np.meshgrid(self._grid, self._grid, indexing="ij")
        clear = np.ones(gx.shape, dtype=bool)
        reach = c.obstacle_radius + c.collision_distance + c.goal_radius
        for ox, oy in self._obstacles:
            clear &= np.hypot(gx - ox, gy - oy) >= reach
        clear &= np.hypot(gx - c.start[0], gy - c.start[1]) >= c.goal_min_distance
        if clear.sum() < 2:
            raise ConfigError("plant unicycle: almost no goal-grid point is clear of the "
                              "obstacles and the start pose", "enlarge goal_range")
        self._clear = clear
        self._rngs: list[np.random.Generator] | None = None
        self._params = np.array([self.dt, c.omega_max, c.v, c.v_max, half, c.collision_distance,
                                 c.goal_radius, c.obstacle_radius, *c.start], dtype=np.float64)
        self._pure = kernels.PlantKernel(self._state(None), _move_row, _observe,
                                         self.event_names, self.observation_spec.size)
        self._kernel = self._pure

    # ------------------------------------------------------------------ goals

    def bind_rngs(self, rngs: Sequence[np.random.Generator]) -> None:
        """Per-experiment generators for the goals drawn during a run; row i uses rngs[i]."""
        self._rngs = list(rngs)
        self._kernel = kernels.PlantKernel(self._state(self._rngs), _step_events_row,
                                           _observe, self.event_names,
                                           self.observation_spec.size)

    def _draw_goal(self, rng: np.random.Generator, px: float,
                   py: float) -> tuple[float, float, float]:
        """A goal-grid point clear of the obstacles, the start pose and the robot at (px, py),
        and its distance from (px, py) (``_draw_goal_row``, which the compiled loop calls)."""
        gx, gy, d = _draw_goal_row(draws.addresses([rng]), 0, self._grid, self._clear, px, py,
                                   float(self.config.goal_min_distance))
        if math.isnan(gx):  # pragma: no cover - _clear has >= 2 points, each drawn w.p. 1/n^2
            raise no_goal_error()
        return gx, gy, d

    def initial_state(self, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        """The start pose and a first goal drawn from ``rngs[i]`` (role PLANT_INIT)."""
        x0 = np.empty((len(rngs), 6))
        sx, sy, st = self._start
        for i, rng in enumerate(rngs):
            gx, gy, d = self._draw_goal(rng, sx, sy)
            x0[i] = (sx, sy, st, gx, gy, d)
        return x0

    # ------------------------------------------------------------------ dynamics

    def _check(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.ascontiguousarray(x, dtype=np.float64)
        u = np.ascontiguousarray(u, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 6 or u.ndim != 2 or u.shape[0] != x.shape[0] or \
                u.shape[1] != self.action_spec.size:
            raise ContractError(f"plant unicycle: x {x.shape}, u {u.shape}",
                                f"pass x (B, 6) and u (B, {self.action_spec.size})")
        return x, u

    def _state(self, rngs: Sequence[np.random.Generator] | None) -> UnicycleState:
        c = self.config
        return UnicycleState(
            self._params, np.ascontiguousarray(self._obstacles), self._grid, self._clear,
            float(c.goal_min_distance),
            draws.addresses(rngs) if rngs else np.zeros((0, 2), dtype=np.int64),
            float(self._half), float(c.obstacle_radius), int(self._sectors), int(c.laser_rays),
            float(c.laser_max_range))

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The next state without drawing goals: pure and RNG-free (see the module docstring);
        ``_move_row`` on every row."""
        return kernels.step_rows(self._pure, *self._check(x, u))[0]

    def step_events(self, x: np.ndarray,
                    u: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The next state (a reached goal respawned from rngs[i]) and the events of the step;
        ``_step_events_row`` on every row."""
        x, u = self._check(x, u)
        if self._rngs is None or len(self._rngs) != x.shape[0]:
            out, ev = kernels.step_rows(self._pure, x, u)
            if ev[:, 0].any():
                raise ContractError("plant unicycle: step_events needs one generator per row",
                                    "call bind_rngs(rngs) with len(rngs) == B first")
        else:
            out, ev = kernels.step_rows(self._kernel, x, u)
        return out, {name: ev[:, i].copy() for i, name in enumerate(self.event_names)}

    # ------------------------------------------------------------------ observations

    def observe(self, x: np.ndarray) -> np.ndarray:
        """(distance, bearing) to the goal, plus the laser sectors' minimum ranges
        (``_observe`` on every row)."""
        return kernels.observe_rows(self._pure, x)

    def kernel(self) -> kernels.PlantKernel | None:
        """The row kernels (``bench.kernels``) of ``step_events`` and ``observe``, with the
        rows' goal generators (:meth:`bind_rngs`), or None if a subclass changes one of them
        or no generators are bound."""
        if not kernels.unchanged(self, Unicycle, "step", "step_events", "observe",
                                 "initial_state", "kernel", "_state", "bind_rngs"):
            return None
        if self._rngs is None:
            return None
        return self._kernel

    def scene(self) -> ArenaScene:
        """What the viewer logs draw: the robot's pose and goal, the walls at ±arena/2, the
        obstacles; ``cmd_vel`` is (v, ω), v fixed under control = "omega"."""
        c = self.config
        r = float(c.obstacle_radius)
        return ArenaScene(
            x="x", y="y", heading="theta", goal_x="goal_x", goal_y="goal_y",
            half=float(c.arena) / 2,
            obstacles=tuple((float(a), float(b), r) for a, b in
                            (STAGE2_OBSTACLES if c.obstacles else ())),
            goal_radius=float(c.goal_radius), robot_radius=ROBOT_RADIUS, turn="omega",
            speed="v" if "v" in self.action_spec.names else None, fixed_speed=float(c.v))

    def draw_goal(self, row: int, px: float, py: float) -> tuple[float, float, float]:
        """Row ``row``'s next goal for a robot at (px, py) and its distance, as
        ``step_events`` sets them (from ``rngs[row]`` of :meth:`bind_rngs`)."""
        if self._rngs is None or not 0 <= row < len(self._rngs):
            raise ContractError("plant unicycle: step_events needs one generator per row",
                                "call bind_rngs(rngs) with len(rngs) == B first")
        return self._draw_goal(self._rngs[row], px, py)

    def distance_bearing(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance and bearing (robot frame, (−π, π]) to the goal, each (B,): the first two
        observations."""
        obs = kernels.observe_rows(self._pure, x)
        return obs[:, 0].copy(), obs[:, 1].copy()


class UnicycleState(NamedTuple):
    """What the unicycle's row kernels read: ``params`` (dt, ω_max, v, v_max, half the arena,
    collision distance, goal radius, obstacle radius, start pose), the obstacles, the goal
    grid and its clear points, and the rows' goal generators (``bench.draws.addresses``; the
    plant keeps the generators)."""

    params: np.ndarray
    obstacles: np.ndarray
    grid: np.ndarray
    clear: np.ndarray
    goal_min_distance: float
    generators: np.ndarray
    half: float
    obstacle_radius: float
    sectors: int
    rays: int
    max_range: float


@kernels.row_kernel
def _draw_goal_row(generators, b, grid, clear, px, py, min_d):  # pragma: no cover - jit
    """A goal for a robot at (px, py) from row b's generator: grid points (grid[i], grid[j])
    with i, j uniform (``integers(0, n)``, numpy's draw for draw: ``bench.draws``), until
    one is ``clear`` and at least ``min_d`` from (px, py); returns (gx, gy, distance), NaNs
    after 100000 draws. The distance is libm's hypot (numba's ``math.hypot`` and numpy's
    ``np.hypot``; Python's ``math.hypot`` rounds differently in some cases)."""
    n = grid.shape[0]
    for _ in range(100000):
        i = draws.integers(generators, b, n)
        j = draws.integers(generators, b, n)
        if clear[i, j]:
            gx = grid[i]
            gy = grid[j]
            d = math.hypot(gx - px, gy - py)
            if d >= min_d:
                return gx, gy, d
    return np.nan, np.nan, np.nan


@kernels.row_kernel
def _step_row(x, u, out, p, obstacles):  # pragma: no cover - jit
    """The unicycle's motion of one row: writes the next state, returns (goal, collision) as
    0/1 (a reached goal not yet respawned)."""
    dt, w_max, v_fixed, v_max, half, coll_d, goal_r, obs_r = p[0], p[1], p[2], p[3], p[4], \
        p[5], p[6], p[7]
    sx, sy, st = p[8], p[9], p[10]
    two = u.shape[0] == 2
    w = min(max(u[0], -w_max), w_max)
    v = min(max(u[1], 0.0), v_max) if two else v_fixed
    th = x[2]
    h = 0.5 * w * dt
    if abs(h) < 1e-4:
        sinc = 1.0 - h * h / 6.0 + h * h * h * h / 120.0
    else:
        sinc = math.sin(h) / h
    chord = v * dt * sinc
    nx = x[0] + chord * math.cos(th + h)
    ny = x[1] + chord * math.sin(th + h)
    nth = wrap_angle_kernel(th + w * dt)
    gx, gy, d0 = x[3], x[4], x[5]
    hit = half - abs(nx) < coll_d or half - abs(ny) < coll_d
    for k in range(obstacles.shape[0]):
        if math.hypot(nx - obstacles[k, 0], ny - obstacles[k, 1]) - obs_r < coll_d:
            hit = True
    reached = False
    if hit:
        nx, ny, nth = sx, sy, st
        d0 = math.hypot(gx - sx, gy - sy)
    elif math.hypot(gx - nx, gy - ny) < goal_r:
        reached = True
    out[0] = nx
    out[1] = ny
    out[2] = nth
    out[3] = gx
    out[4] = gy
    out[5] = d0
    return (1.0 if reached else 0.0), (1.0 if hit else 0.0)


@kernels.row_kernel
def _move_row(s, b, x, u, x_next, events):  # pragma: no cover - jit
    """``Unicycle.step`` of one row: the motion and the events, without a new goal."""
    events[0], events[1] = _step_row(x, u, x_next, s.params, s.obstacles)


@kernels.row_kernel
def _step_events_row(s, b, x, u, x_next, events):  # pragma: no cover - jit
    """``Unicycle.step_events`` of one row: the motion and the events; a reached goal is
    respawned from row b's generator (``_draw_goal_row``; NaN if none was found)."""
    goal, collision = _step_row(x, u, x_next, s.params, s.obstacles)
    events[0] = goal
    events[1] = collision
    if goal != 0.0:
        gx, gy, gd = _draw_goal_row(s.generators, b, s.grid, s.clear, x_next[0], x_next[1],
                                    s.goal_min_distance)
        x_next[3] = gx
        x_next[4] = gy
        x_next[5] = gd


@kernels.row_kernel
def _ray(px, py, c, s, half, obstacles, obs_r, max_range):  # pragma: no cover - jit
    """Distance along the unit ray (c, s) from (px, py) to the first wall or cylinder."""
    best = max_range
    if c > 1e-12:
        best = min(best, (half - px) / c)
    elif c < -1e-12:
        best = min(best, (-half - px) / c)
    if s > 1e-12:
        best = min(best, (half - py) / s)
    elif s < -1e-12:
        best = min(best, (-half - py) / s)
    for k in range(obstacles.shape[0]):
        ox = px - obstacles[k, 0]
        oy = py - obstacles[k, 1]
        b = ox * c + oy * s
        disc = b * b - (ox * ox + oy * oy - obs_r * obs_r)
        if disc >= 0.0:
            t = -b - math.sqrt(disc)
            if t < 0.0:
                t = -b + math.sqrt(disc)  # inside the cylinder: the exit (never in a run)
            if 0.0 <= t < best:
                best = t
    return max(best, 0.0)


@kernels.row_kernel
def _observe_row(x, out, half, obstacles, obs_r, sectors, rays, max_range):  # pragma: no cover
    """The observation of one row: distance and bearing to the goal, laser sectors."""
    per = rays // sectors if sectors > 0 else 1
    out[0], out[1] = distance_bearing_row(x)
    for k in range(sectors):
        out[2 + k] = max_range
    for r in range(rays if sectors > 0 else 0):
        # Ray r points at θ + 2π r / rays; sector k spans rays centred on 2π k / sectors.
        a = x[2] + 2.0 * np.pi * r / rays
        d = _ray(x[0], x[1], math.cos(a), math.sin(a), half, obstacles, obs_r, max_range)
        k = ((r + per // 2) // per) % sectors
        if d < out[2 + k]:
            out[2 + k] = d


@kernels.row_kernel
def _observe(s, b, x, obs):  # pragma: no cover - jit
    """``Unicycle.observe`` of one row."""
    _observe_row(x, obs, s.half, s.obstacles, s.obstacle_radius, s.sectors, s.rays,
                 s.max_range)


@kernels.inline
def distance_bearing_row(x):  # pragma: no cover - jit
    """Distance and bearing (robot frame, wrapped to (−π, π]) to the goal of one state row
    (the first two observations; the navigation rewards use it too)."""
    dx = x[3] - x[0]
    dy = x[4] - x[1]
    return math.hypot(dx, dy), wrap_angle_kernel(math.atan2(dy, dx) - x[2])


def no_goal_error() -> ContractError:
    """No goal-grid point was drawn clear of the obstacles and the robot (unreachable for a
    grid with at least two clear points)."""
    return ContractError("plant unicycle: no free goal position found",
                         "check goal_range and goal_min_distance")
