"""Procedural urban street scenes, sampled per world in JAX (inside jit, no host round trip).

A scene is a straight street along x: a road (with a crosswalk), kerbs, sidewalks on both sides
(styles: narrow, with tree pits, with a grass verge, wide commercial), building facades behind
them, static obstacles from a catalogue on the walkable area and pedestrians walking along and
across the sidewalks. Everything lives in fixed-capacity slots; unused slots are switched off
(``*_on`` masks) and parked below the ground in physics. Side index 0 is north (+y), 1 south.

The walkable area is the two sidewalk bands minus tree pits, plus the crosswalk.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jp
from flax import struct

from envs.config import TASKS, SceneConfig

PIT = 1.2                 # tree-pit side length [m]
NUM_PITS = 8              # pit slots per side
PED_RADIUS = 0.25
PED_HEIGHT = 1.75
HIDDEN_Z = -20.0          # where switched-off slots are parked in physics

# Obstacle catalogue: (name, rgb). Boxes: bins, benches, planters, barriers (half sizes drawn
# per style). Round: bollards, hydrants, poles, cones (radius, height drawn per style).
BOX_KINDS = ("bin", "bench", "planter", "barrier")
ROUND_KINDS = ("bollard", "hydrant", "pole", "cone")


@struct.dataclass
class Palette:
    road: jax.Array          # [3] asphalt
    sidewalk: jax.Array      # [3] paving
    sidewalk_alt: jax.Array  # [3] tile seams / alternate pavers
    kerb: jax.Array          # [3]
    grass: jax.Array         # [3]
    soil: jax.Array          # [3] tree pits
    marking: jax.Array       # [3] crosswalk and lane markings
    facade: jax.Array        # [2, 3] per side
    window: jax.Array        # [3]
    tile: jax.Array          # [] tile size [m]
    light: jax.Array         # [] gain on the sun-lit shading (1: the standard light)


@struct.dataclass
class Layout:
    """One world's scene. Shapes: NB box slots, NR round slots, NP pedestrians, P path points."""

    road_half: jax.Array      # [] half width of the road
    walk_lo: jax.Array        # [2] |y| where the sidewalk starts (kerb + verge)
    walk_hi: jax.Array        # [2] |y| where it ends
    facade_y: jax.Array       # [2] |y| of the building facade
    facade_h: jax.Array       # [2] facade height
    pit_x: jax.Array          # [2, NUM_PITS] tree-pit centres (x); pits hug the kerb side
    pit_on: jax.Array         # [2, NUM_PITS] bool
    cross_x: jax.Array        # [] crosswalk centre
    cross_half: jax.Array     # [] crosswalk half width (along x)
    half_length: jax.Array    # [] street spans x in [-half_length, half_length]
    palette: Palette
    box_pos: jax.Array        # [NB, 2]
    box_yaw: jax.Array        # [NB]
    box_half: jax.Array       # [NB, 3] half extents (x, y, z); the box stands on the ground
    box_rgb: jax.Array        # [NB, 3]
    box_on: jax.Array         # [NB] bool
    round_pos: jax.Array      # [NR, 2]
    round_radius: jax.Array   # [NR]
    round_height: jax.Array   # [NR] total height
    round_rgb: jax.Array      # [NR, 3]
    round_on: jax.Array       # [NR] bool
    ped_pos: jax.Array        # [NP, 2] at reset
    ped_vel: jax.Array        # [NP, 2]
    ped_lo: jax.Array         # [NP, 2] lower corner of the box a pedestrian bounces in
    ped_hi: jax.Array         # [NP, 2]
    ped_rgb: jax.Array        # [NP, 3]
    ped_on: jax.Array         # [NP] bool
    start: jax.Array          # [2]
    start_yaw: jax.Array      # []
    goal: jax.Array           # [2]
    goal_yaw: jax.Array       # [] heading of the path at the goal (goal image pose)
    path: jax.Array           # [P, 2] reference global path, start to goal
    path_len: jax.Array       # [] its length
    task: jax.Array           # [] int32 index into TASKS (empty, obstacle, pedestrian, both)


# The held-out palettes: centre colours per surface and the half width of the uniform noise
# drawn around them (`_palette`, split "heldout"). Wide train styles keep out of these boxes.
HELDOUT_COLOURS = {
    "sidewalk": ((0.62, 0.34, 0.30), (0.42, 0.42, 0.46), 0.04),
    "facade": ((0.35, 0.45, 0.62), (0.55, 0.62, 0.48), 0.05),
    "road": ((0.18, 0.19, 0.24), 0.03),
    "grass": ((0.50, 0.55, 0.26), 0.05),
}
STYLE_MARGIN = 0.09    # wide train colours stay this far (L-inf) from every held-out centre


def push_out(c: jax.Array, centre, radius: float) -> jax.Array:
    """Move colours ``c [..., 3]`` that lie within L-inf ``radius`` of ``centre [3]`` radially
    onto that box's surface; others stay."""
    d = c - jp.asarray(centre)
    m = jp.abs(d).max(-1, keepdims=True)
    inside = m < radius
    at_centre = m < 1e-6                                  # the centre itself: push along +1
    d, m = jp.where(at_centre, jp.ones_like(d), d), jp.where(at_centre, 1.0, m)
    return jp.where(inside, jp.asarray(centre) + d * (radius / m), c)


def _outside_heldout(c: jax.Array, surface: str) -> jax.Array:
    for centre in HELDOUT_COLOURS[surface][:-1]:
        c = push_out(c, centre, STYLE_MARGIN)
    return c


def _palette(key: jax.Array, split: str, styles: str = "narrow") -> Palette:
    if split == "train" and styles == "mixed":
        # each world's palette is its narrow or its wide one, with even odds
        wide = jax.random.bernoulli(jax.random.fold_in(key, 8))
        return jax.tree.map(lambda w, n: jp.where(wide, w, n), _palette(key, split, "wide"),
                            _palette(key, split, "narrow"))
    ks = jax.random.split(key, 8)
    u = lambda k, lo, hi, shape=(): jax.random.uniform(k, shape, minval=lo, maxval=hi)
    light = jp.ones(())
    if split == "train" and styles == "wide":
        # any paving, facade, asphalt and vegetation colour outside the held-out boxes, wider
        # tile sizes (held-out 0.3-0.6 m stays out) and a light gain
        side = _outside_heldout(u(ks[0], 0.15, 0.90, (3,)), "sidewalk")
        facade = _outside_heldout(u(ks[1], 0.10, 0.90, (2, 3)), "facade")
        road = _outside_heldout(u(ks[2], 0.08, 0.42) + u(ks[3], -0.05, 0.05, (3,)), "road")
        grass = _outside_heldout(u(ks[4], 0.10, 0.70, (3,)), "grass")
        tile = u(ks[5], 0.6, 1.6)
        light = u(ks[6], 0.7, 1.3)
    elif split == "train":
        # grey / beige concrete, dark asphalt, brick or stucco facades
        side = jp.array([0.66, 0.65, 0.62]) + u(ks[0], -0.06, 0.06, (3,))
        facade = jp.array([[0.62, 0.36, 0.28], [0.80, 0.75, 0.62]])[
            jax.random.randint(ks[1], (2,), 0, 2)] + u(ks[2], -0.06, 0.06, (2, 3))
        road = jp.full(3, 0.22) + u(ks[3], -0.04, 0.04)
        grass = jp.array([0.28, 0.52, 0.22]) + u(ks[4], -0.05, 0.05, (3,))
        tile = u(ks[5], 0.6, 1.2)
    else:
        # held-out styles: red / dark pavers, bluish asphalt, painted facades, dry grass
        h = HELDOUT_COLOURS
        side = jp.array(h["sidewalk"][:2])[jax.random.randint(ks[0], (), 0, 2)] + u(
            ks[1], -h["sidewalk"][2], h["sidewalk"][2], (3,))
        facade = jp.array(h["facade"][:2])[jax.random.randint(ks[2], (2,), 0, 2)] + u(
            ks[3], -h["facade"][2], h["facade"][2], (2, 3))
        road = jp.array(h["road"][0]) + u(ks[4], -h["road"][1], h["road"][1])
        grass = jp.array(h["grass"][0]) + u(ks[5], -h["grass"][1], h["grass"][1], (3,))
        tile = u(ks[6], 0.3, 0.6)
    return Palette(
        road=road, sidewalk=side, sidewalk_alt=side * 0.85, kerb=jp.array([0.80, 0.80, 0.78]),
        grass=grass, soil=jp.array([0.36, 0.25, 0.16]), marking=jp.array([0.93, 0.93, 0.90]),
        facade=jp.clip(facade, 0, 1), window=jp.array([0.20, 0.27, 0.35]), tile=tile,
        light=light)


def _sides(key: jax.Array, split: str):
    """Sidewalk style per side: 0 narrow, 1 tree pits, 2 grass verge, 3 wide commercial."""
    ks = jax.random.split(key, 6)
    style = jax.random.randint(ks[0], (2,), 0, 4)
    u = lambda k, lo, hi: jax.random.uniform(k, (2,), minval=lo, maxval=hi)
    if split == "train":
        widths = jp.stack([u(ks[1], 2.2, 2.8), u(ks[1], 3.2, 4.2), u(ks[1], 2.4, 3.2),
                           u(ks[1], 5.0, 7.0)])
    else:
        widths = jp.stack([u(ks[1], 1.9, 2.3), u(ks[1], 3.8, 4.8), u(ks[1], 3.0, 3.8),
                           u(ks[1], 6.5, 8.0)])
    width = jp.take_along_axis(widths, style[None], axis=0)[0]
    verge = jp.where(style == 2, u(ks[2], 1.0, 2.0), 0.0)
    setback = jp.where(style == 3, 0.0, u(ks[3], 0.0, 2.5))
    return style, width, verge, setback


def walkable(layout: Layout, xy: jax.Array) -> jax.Array:
    """Whether points ``xy [..., 2]`` lie on the walkable area -> bool [...]."""
    x, y = xy[..., 0], xy[..., 1]
    side = jp.where(y >= 0, 0, 1)
    ay = jp.abs(y)
    lo, hi = layout.walk_lo[side], layout.walk_hi[side]
    on_band = (ay >= lo) & (ay <= hi) & (jp.abs(x) <= layout.half_length)
    px = layout.pit_x[side]                                   # [..., NUM_PITS]
    in_pit = ((jp.abs(x[..., None] - px) <= PIT / 2) & (ay[..., None] <= lo[..., None] + PIT)
              & layout.pit_on[side]).any(-1)
    on_cross = (jp.abs(x - layout.cross_x) <= layout.cross_half) & (ay <= lo)
    return (on_band & ~in_pit) | on_cross


def _resample(poly: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    """Resample a polyline ``[K, 2]`` to ``n`` points equally spaced by arc length."""
    seg = jp.linalg.norm(jp.diff(poly, axis=0), axis=-1)
    cum = jp.concatenate([jp.zeros(1), jp.cumsum(seg)])
    total = cum[-1]
    s = jp.linspace(0.0, 1.0, n) * total
    x = jp.interp(s, cum, poly[:, 0])
    y = jp.interp(s, cum, poly[:, 1])
    return jp.stack([x, y], -1), total


def path_progress(path: jax.Array, xy: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Arc length of the projection of ``xy [2]`` on ``path [P, 2]``, and the distance to it."""
    a, b = path[:-1], path[1:]
    ab = b - a
    seg_len = jp.linalg.norm(ab, axis=-1)
    t = jp.clip(((xy - a) * ab).sum(-1) / jp.maximum(seg_len**2, 1e-9), 0.0, 1.0)
    proj = a + t[:, None] * ab
    dist = jp.linalg.norm(proj - xy, axis=-1)
    i = jp.argmin(dist)
    cum = jp.concatenate([jp.zeros(1), jp.cumsum(seg_len)])
    return cum[i] + t[i] * seg_len[i], dist[i]


def _lane_y(key, side, lo, hi, pits, margin=0.55):
    """A lateral position (signed y) on a sidewalk band, clear of its tree pits."""
    lo_free = lo + jp.where(pits, PIT, 0.0) + margin
    hi_free = jp.maximum(hi - margin, lo_free + 0.05)
    ay = jax.random.uniform(key, (), minval=lo_free, maxval=hi_free)
    return jp.where(side == 0, ay, -ay)


def task_index(task: str) -> int:
    """Index of a task name in ``TASKS`` (a clear error for an unknown name)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r} (known: {', '.join(TASKS)})")
    return TASKS.index(task)


def sample_layout(key: jax.Array, cfg: SceneConfig, task: str | jax.Array, split: str,
                  route_key: jax.Array | None = None) -> Layout:
    """Sample one world's layout. Pure and jittable; the same keys give the same layout.

    ``task`` is a name or a (traced) index into ``TASKS``, so one batch can mix tasks.
    ``route_key``, when given, draws the start/goal route, obstacles and pedestrians apart from
    the street itself (drawn from ``key``): several routes per scene, and the four tasks of a
    (scene, route) share the street, the route, and obstacle / pedestrian placements.
    """
    task = jp.asarray(task_index(task) if isinstance(task, str) else task)
    has_obstacles = (task == 1) | (task == 3)
    has_pedestrians = (task == 2) | (task == 3)
    k = iter(jax.random.split(key, 40))
    half_length = jp.asarray(cfg.street_length / 2, jp.float32)   # not weakly typed: a
    # restored checkpoint holds strong types, and the program must not change on resume
    road_lo, road_hi = (3.0, 5.0) if split == "train" else (3.5, 6.0)
    road_half = jax.random.uniform(next(k), (), minval=road_lo, maxval=road_hi)
    style, width, verge, setback = _sides(next(k), split)
    walk_lo = road_half + verge
    walk_hi = walk_lo + width
    facade_y = walk_hi + setback
    facade_h = jax.random.uniform(next(k), (2,), minval=6.0, maxval=16.0)
    has_pits = style == 1
    spacing = jax.random.uniform(next(k), (2,), minval=6.0, maxval=9.0)
    offset = jax.random.uniform(next(k), (2,), minval=0.0, maxval=1.0)
    pit_x = (jp.arange(NUM_PITS)[None] - (NUM_PITS - 1) / 2 + offset[:, None]) * spacing[:, None]
    cross_x = jax.random.uniform(next(k), (), minval=-15.0, maxval=15.0)
    cross_half = jax.random.uniform(next(k), (), minval=1.5, maxval=2.2)
    pit_on = has_pits[:, None] & (jp.abs(pit_x - cross_x) > cross_half + PIT)
    pit_on &= jp.abs(pit_x) < half_length - 1.0

    # --- start, goal and the reference path ---------------------------------------------
    palette_key = next(k)
    if route_key is not None:
        k = iter(jax.random.split(route_key, 40))
    s_side = jax.random.randint(next(k), (), 0, 2)
    crossing = jax.random.uniform(next(k)) < cfg.crossing_prob
    g_side = jp.where(crossing, 1 - s_side, s_side)
    d_lo, d_hi = cfg.goal_distance
    dist = jax.random.uniform(next(k), (), minval=d_lo, maxval=d_hi)
    direction = jp.where(jax.random.uniform(next(k)) < 0.5, 1.0, -1.0)
    ys = _lane_y(next(k), s_side, walk_lo[s_side], walk_hi[s_side], has_pits[s_side])
    yg = _lane_y(next(k), g_side, walk_lo[g_side], walk_hi[g_side], has_pits[g_side])
    # along-street offset so that the straight-line start-goal distance is `dist`
    dx = jp.sqrt(jp.maximum(dist**2 - (yg - ys) ** 2, 1.0))
    lim = half_length - 3.0
    xs_same = jax.random.uniform(next(k), (), minval=-lim, maxval=lim - dx) * 1.0
    xs_same = jp.where(direction > 0, xs_same, -xs_same)
    # crossing: start and goal around the crosswalk
    frac = jax.random.uniform(next(k), (), minval=0.2, maxval=0.8)
    xs_cross = jp.clip(cross_x - direction * frac * dx, -lim, lim)
    xs = jp.where(crossing, xs_cross, xs_same)
    xg = jp.clip(xs + direction * dx, -lim, lim)
    start, goal = jp.stack([xs, ys]), jp.stack([xg, yg])
    cross_poly = jp.stack([start, jp.stack([cross_x, ys]), jp.stack([cross_x, yg]), goal])
    line_poly = jp.stack([start, start + (goal - start) / 3, start + 2 * (goal - start) / 3,
                          goal])
    path, path_len = _resample(jp.where(crossing, cross_poly, line_poly), cfg.path_points)
    d0 = path[1] - path[0]
    d1 = path[-1] - path[-2]
    start_yaw = jp.arctan2(d0[1], d0[0]) + jax.random.uniform(next(k), (), minval=-0.3,
                                                               maxval=0.3)
    goal_yaw = jp.arctan2(d1[1], d1[0])

    base = dict(road_half=road_half, walk_lo=walk_lo, walk_hi=walk_hi, facade_y=facade_y,
                facade_h=facade_h, pit_x=pit_x, pit_on=pit_on, cross_x=cross_x,
                cross_half=cross_half, half_length=half_length,
                palette=_palette(palette_key, split, cfg.train_styles), start=start,
                start_yaw=start_yaw, goal=goal, goal_yaw=goal_yaw, path=path, path_len=path_len,
                task=task.astype(jp.int32))
    partial = Layout(**base, **_empty_slots(cfg))
    obstacles = _obstacles(next(k), partial, cfg, split, has_obstacles)
    peds = _pedestrians(next(k), partial, cfg, split, has_pedestrians)
    return partial.replace(**obstacles, **peds)


def _empty_slots(cfg: SceneConfig) -> dict:
    nb, nr, npd = cfg.max_box_obstacles, cfg.max_round_obstacles, cfg.max_pedestrians
    z2 = lambda n: jp.zeros((n, 2))
    return dict(box_pos=z2(nb), box_yaw=jp.zeros(nb), box_half=jp.full((nb, 3), 0.3),
                box_rgb=jp.zeros((nb, 3)), box_on=jp.zeros(nb, bool), round_pos=z2(nr),
                round_radius=jp.full(nr, 0.1), round_height=jp.ones(nr),
                round_rgb=jp.zeros((nr, 3)), round_on=jp.zeros(nr, bool), ped_pos=z2(npd),
                ped_vel=z2(npd), ped_lo=z2(npd), ped_hi=z2(npd), ped_rgb=jp.zeros((npd, 3)),
                ped_on=jp.zeros(npd, bool))


def _place(key: jax.Array, layout: Layout, n: int, radius: jax.Array, near_path: float):
    """``n`` obstacle centres on the walkable area: some on/near the path, some anywhere.

    Returns ``pos [n, 2]`` and ``ok [n]``: whether the spot is walkable with ``radius`` clear
    of the band edges and clear of the start and goal.
    """
    k = jax.random.split(key, 6)
    s = jax.random.uniform(k[0], (n,), minval=0.12, maxval=0.92)
    on_path = jax.vmap(lambda q: _path_point(layout.path, q))(s)
    on_path += jax.random.normal(k[1], (n, 2)) * jp.array([0.3, 0.6])
    side = jax.random.randint(k[2], (n,), 0, 2)
    lo, hi = layout.walk_lo[side] + radius, layout.walk_hi[side] - radius
    ay = jax.random.uniform(k[3], (n,)) * jp.maximum(hi - lo, 0.0) + lo
    anywhere = jp.stack([jax.random.uniform(k[4], (n,), minval=-1, maxval=1)
                         * (layout.half_length - 2.0), jp.where(side == 0, ay, -ay)], -1)
    pos = jp.where((jax.random.uniform(k[5], (n,)) < near_path)[:, None], on_path, anywhere)
    # every footprint corner must be walkable and the start/goal kept clear
    offs = jp.array([[1, 1], [1, -1], [-1, 1], [-1, -1], [0, 0]], jp.float32)
    corners = pos[:, None] + offs[None] * radius[:, None, None]
    ok = walkable(layout, corners).all(-1)
    ok &= jp.linalg.norm(pos - layout.start, axis=-1) > radius + 1.6
    ok &= jp.linalg.norm(pos - layout.goal, axis=-1) > radius + 1.4
    # leave a passage: a narrow band keeps at least 0.9 m beside the obstacle
    band = layout.walk_hi[jp.where(pos[:, 1] >= 0, 0, 1)] - layout.walk_lo[
        jp.where(pos[:, 1] >= 0, 0, 1)]
    ok &= band - 2 * radius > 0.9
    return pos, ok


def _arc_lengths(path: jax.Array) -> jax.Array:
    """Arc length at each point of ``path [P, 2]`` -> ``[P]`` (0 at the start)."""
    seg = jp.linalg.norm(jp.diff(path, axis=0), axis=-1)
    return jp.concatenate([jp.zeros(1), jp.cumsum(seg)])


def _interp_path(path: jax.Array, cum: jax.Array, s: jax.Array) -> jax.Array:
    return jp.stack([jp.interp(s, cum, path[:, 0]), jp.interp(s, cum, path[:, 1])], -1)


def path_point_at(path: jax.Array, s: jax.Array) -> jax.Array:
    """Points of ``path [P, 2]`` at arc lengths ``s [...]`` (clipped to its ends) -> [..., 2]."""
    return _interp_path(path, _arc_lengths(path), s)


ROUTE_WAYPOINTS = 3       # a route's planner waypoints: its turns (two on a crossing) and the goal


def route_waypoints(layout: Layout) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The route as a path planner hands it to a local navigation policy: its turns and the
    goal -> ``points [3, 2]``, ``yaws [3]`` (heading of the leg arriving there) and arc
    lengths ``s [3]`` along ``layout.path``. A crossing route turns onto the crosswalk at
    ``(cross_x, y_start)`` and off it at ``(cross_x, y_goal)``; a route along one sidewalk
    has no turn, so all three are the goal."""
    start, goal = layout.start, layout.goal
    crossing = jp.sign(start[1]) != jp.sign(goal[1])
    c1 = jp.stack([layout.cross_x, start[1]])
    c2 = jp.stack([layout.cross_x, goal[1]])
    points = jp.where(crossing, jp.stack([c1, c2, goal]), jp.stack([goal, goal, goal]))
    prev = jp.where(crossing, jp.stack([start, c1, c2]), jp.stack([start, start, start]))
    leg = points - prev
    yaws = jp.arctan2(leg[:, 1], leg[:, 0])
    s = jp.where(crossing, jp.cumsum(jp.linalg.norm(leg, axis=-1)), layout.path_len)
    return points, yaws, s


def route_target(layout: Layout, xy: jax.Array, reach: float) -> jax.Array:
    """Index of the route waypoint the robot at ``xy [2]`` heads for: the first whose arc
    length lies more than ``reach`` metres beyond the robot's progress along the path (the
    goal once every turn is behind it) -> int32 []."""
    _, _, s = route_waypoints(layout)
    progress, _ = path_progress(layout.path, xy)
    ahead = s[:-1] > progress + reach
    return jp.where(ahead.any(), jp.argmax(ahead), ROUTE_WAYPOINTS - 1).astype(jp.int32)


def _path_point(path: jax.Array, q: jax.Array) -> jax.Array:
    """The point of ``path`` at the fraction ``q`` of its length -> ``[2]``."""
    cum = _arc_lengths(path)
    return _interp_path(path, cum, q * cum[-1])


def _obstacles(key, layout: Layout, cfg: SceneConfig, split: str, active: bool) -> dict:
    nb, nr = cfg.max_box_obstacles, cfg.max_round_obstacles
    k = jax.random.split(key, 12)
    big = 1.25 if split == "heldout" else 1.0
    # boxes: per-slot kind -> half extents (x, y, z) ranges and colours
    kind_b = jax.random.randint(k[0], (nb,), 0, len(BOX_KINDS))
    lo_b = jp.array([[0.25, 0.25, 0.50], [0.75, 0.25, 0.25], [0.40, 0.40, 0.35],
                     [0.90, 0.12, 0.50]])
    hi_b = jp.array([[0.35, 0.35, 0.60], [1.00, 0.32, 0.30], [0.60, 0.60, 0.50],
                     [1.20, 0.18, 0.55]])
    rgb_b = jp.array([[0.10, 0.35, 0.15], [0.45, 0.28, 0.12], [0.55, 0.50, 0.45],
                      [0.90, 0.45, 0.10]])
    if split == "heldout":
        rgb_b = jp.array([[0.15, 0.20, 0.55], [0.30, 0.30, 0.32], [0.60, 0.35, 0.25],
                          [0.95, 0.85, 0.15]])
    box_half = (lo_b[kind_b] + jax.random.uniform(k[1], (nb, 3)) * (hi_b - lo_b)[kind_b]) * big
    box_half = box_half.at[:, 2].set(box_half[:, 2] / big)
    box_yaw = jp.where(jax.random.uniform(k[2], (nb,)) < 0.7, 0.0,
                       jax.random.uniform(k[3], (nb,), minval=-0.6, maxval=0.6))
    box_rad = jp.linalg.norm(box_half[:, :2], axis=-1)
    box_pos, box_ok = _place(k[4], layout, nb, box_rad, near_path=0.5)

    kind_r = jax.random.randint(k[5], (nr,), 0, len(ROUND_KINDS))
    lo_r = jp.array([[0.08, 0.8], [0.14, 0.7], [0.07, 3.0], [0.13, 0.6]])
    hi_r = jp.array([[0.12, 1.0], [0.18, 0.9], [0.10, 4.5], [0.17, 0.8]])
    rgb_r = jp.array([[0.30, 0.30, 0.30], [0.80, 0.12, 0.10], [0.20, 0.22, 0.25],
                      [1.00, 0.50, 0.05]])
    if split == "heldout":
        rgb_r = jp.array([[0.70, 0.68, 0.60], [0.90, 0.80, 0.10], [0.05, 0.30, 0.15],
                          [0.95, 0.95, 0.95]])
    rr = lo_r[kind_r] + jax.random.uniform(k[6], (nr, 2)) * (hi_r - lo_r)[kind_r]
    round_radius, round_height = rr[:, 0] * big, rr[:, 1]
    round_pos, round_ok = _place(k[7], layout, nr, round_radius, near_path=0.5)

    n_total = nb + nr
    n_on = jax.random.randint(k[8], (), cfg.obstacles_min, cfg.obstacles_max + 1)
    rank = jp.argsort(jax.random.uniform(k[9], (n_total,)))   # random subset of slots
    want = rank < n_on
    ok = jp.concatenate([box_ok, round_ok]) & want & active
    # drop obstacles overlapping an earlier one (slots in order: boxes then round)
    pos = jp.concatenate([box_pos, round_pos])
    rad = jp.concatenate([box_rad, round_radius])
    d = jp.linalg.norm(pos[:, None] - pos[None], axis=-1) - rad[:, None] - rad[None]
    earlier = jp.tril(jp.ones((n_total, n_total), bool), -1)

    def keep(i, on):
        clash = (d[i] < 1.0) & earlier[i] & on
        return on.at[i].set(on[i] & ~clash.any())

    ok = jax.lax.fori_loop(0, n_total, keep, ok)
    shade = 1.0 + jax.random.uniform(k[10], (n_total, 1), minval=-0.1, maxval=0.1)
    box_rgb = jp.clip(rgb_b[kind_b] * shade[:nb], 0, 1)
    round_rgb = jp.clip(rgb_r[kind_r] * shade[nb:], 0, 1)
    if split == "train" and cfg.obstacle_luma_min > 0:   # off: the program is unchanged
        box_rgb = luma_floor(box_rgb, layout.palette.sidewalk, cfg.obstacle_luma_min)
        round_rgb = luma_floor(round_rgb, layout.palette.sidewalk, cfg.obstacle_luma_min)
    return dict(box_pos=box_pos, box_yaw=box_yaw, box_half=box_half,
                box_rgb=box_rgb, box_on=ok[:nb],
                round_pos=round_pos, round_radius=round_radius, round_height=round_height,
                round_rgb=round_rgb, round_on=ok[nb:])


LUMA = (0.299, 0.587, 0.114)                   # Rec. 601 weights


def luma_floor(rgb: jax.Array, paving: jax.Array, floor: float) -> jax.Array:
    """Colours ``rgb [N, 3]`` whose luma lies within ``floor`` of the paving's (``[3]``) mixed
    with white (lighter) or black (darker) until the difference is exactly ``floor`` -> ``[N,
    3]``. Each keeps its side of the paving where that side has room, else takes the other;
    the rest are returned unchanged. ``floor`` at most 0.5."""
    w = jp.array(LUMA)
    lp, lo = paving @ w, rgb @ w
    lighter = jp.where(lo >= lp, lp + floor <= 1.0, lp - floor < 0.0)
    target = jp.where(lighter, lp + floor, lp - floor)
    t_up = (target - lo) / jp.maximum(1.0 - lo, 1e-6)        # rgb + t (1 - rgb)
    t_down = 1.0 - target / jp.maximum(lo, 1e-6)             # rgb (1 - t)
    out = jp.where(lighter[:, None], rgb + t_up[:, None] * (1.0 - rgb),
                   rgb * (1.0 - t_down[:, None]))
    return jp.where((jp.abs(lo - lp) < floor)[:, None], jp.clip(out, 0.0, 1.0), rgb)


def _pedestrians(key, layout: Layout, cfg: SceneConfig, split: str, active: bool) -> dict:
    """Walkers along a sidewalk (+-x) and crossers walking across the robot's path (+-y)."""
    n = cfg.max_pedestrians
    k = jax.random.split(key, 10)
    vmin, vmax = (0.8, 1.6) if split == "train" else (1.0, 1.6)
    speed = jax.random.uniform(k[0], (n,), minval=vmin, maxval=vmax)
    crosser = jax.random.uniform(k[1], (n,)) < 0.35
    side = jp.where(layout.start[1] >= 0, 0, 1) * jp.ones(n, jp.int32)
    side = jp.where(jax.random.uniform(k[2], (n,)) < 0.75, side, 1 - side)
    lo = layout.walk_lo[side] + PED_RADIUS
    hi = layout.walk_hi[side] - PED_RADIUS
    sgn = jp.where(side == 0, 1.0, -1.0)
    # walkers: a lane on the band, anywhere along the street, heading +-x
    ay = lo + jax.random.uniform(k[3], (n,)) * (hi - lo)
    q = jax.random.uniform(k[4], (n,), minval=0.0, maxval=1.0)
    along = jax.vmap(lambda s: _path_point(layout.path, s))(q)
    x0 = along[:, 0] + jax.random.uniform(k[5], (n,), minval=-8.0, maxval=8.0)
    dir_x = jp.where(jax.random.uniform(k[6], (n,)) < 0.5, 1.0, -1.0)
    # crossers: at a point of the path, walking across the band (bouncing at its edges)
    dir_y = jp.where(jax.random.uniform(k[7], (n,)) < 0.5, 1.0, -1.0)
    pos = jp.where(crosser[:, None], jp.stack([along[:, 0], sgn * ay], -1),
                   jp.stack([x0, sgn * ay], -1))
    vel = jp.where(crosser[:, None], jp.stack([jp.zeros(n), dir_y * speed], -1),
                   jp.stack([dir_x * speed, jp.zeros(n)], -1))
    hl = layout.half_length - 1.0
    ylo = jp.where(sgn > 0, lo, -hi)
    yhi = jp.where(sgn > 0, hi, -lo)
    box_lo = jp.stack([-hl * jp.ones(n), ylo], -1)
    box_hi = jp.stack([hl * jp.ones(n), yhi], -1)
    n_on = jax.random.randint(k[8], (), cfg.pedestrians_min, cfg.pedestrians_max + 1)
    on = (jp.arange(n) < n_on) & active
    on &= jp.linalg.norm(pos - layout.start, axis=-1) > 2.5
    clothes = jax.random.uniform(k[9], (n, 3), minval=0.1, maxval=0.9)
    return dict(ped_pos=pos, ped_vel=vel, ped_lo=box_lo, ped_hi=box_hi, ped_rgb=clothes,
                ped_on=on)


def move_pedestrians(layout: Layout, pos: jax.Array, vel: jax.Array, dt: float):
    """Advance pedestrians by ``dt``, bouncing inside their boxes -> (pos, vel)."""
    new = pos + vel * dt
    over = new > layout.ped_hi
    under = new < layout.ped_lo
    vel = jp.where(over | under, -vel, vel)
    new = jp.clip(new, layout.ped_lo, layout.ped_hi)
    return new, vel


@dataclasses.dataclass(frozen=True)
class SocialForce:
    """Social-force parameters (Helbing & Molnar 1995): relaxation time ``tau`` [s] towards
    the desired velocity, exponential repulsion ``a * exp((r - d) / b)`` [m/s^2] from other
    pedestrians, the robot and obstacles (``d`` centre distance or distance to the surface,
    ``r`` the contact distance), a sideways share ``side`` of the pedestrian/robot repulsion
    (pass on the right: breaks head-on symmetry), the anticipation ``horizon`` [s] and a speed
    cap of ``speed_cap`` x the desired speed."""

    tau: float = 0.5
    a_ped: float = 2.0
    b_ped: float = 0.3
    a_robot: float = 4.0
    b_robot: float = 0.4
    a_obs: float = 2.0
    b_obs: float = 0.2
    side: float = 0.5
    horizon: float = 1.0
    speed_cap: float = 1.3


SOCIAL_FORCE = SocialForce()


def _box_away(layout: Layout, xy: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Distance from points ``xy [N, 2]`` to the (yawed) box footprints and the unit
    direction from the nearest surface point -> ``d [N, NB]``, ``n [N, NB, 2]`` (inside a
    box: ``d = 0``, ``n`` away from its centre)."""
    rel = xy[:, None] - layout.box_pos[None]
    c, s = jp.cos(layout.box_yaw), jp.sin(layout.box_yaw)
    lx = c * rel[..., 0] + s * rel[..., 1]
    ly = -s * rel[..., 0] + c * rel[..., 1]
    hx, hy = layout.box_half[:, 0], layout.box_half[:, 1]
    ox, oy = lx - jp.clip(lx, -hx, hx), ly - jp.clip(ly, -hy, hy)
    d = jp.sqrt(ox**2 + oy**2)
    inside = d < 1e-6
    cx, cy = jp.where(inside, lx, ox), jp.where(inside, ly, oy)
    norm = jp.maximum(jp.sqrt(cx**2 + cy**2), 1e-6)
    cx, cy = cx / norm, cy / norm
    n = jp.stack([c * cx - s * cy, s * cx + c * cy], -1)
    return d, n


def _repel(a: float, b: float, r: jax.Array, d: jax.Array) -> jax.Array:
    """Exponential repulsion magnitude, clipped at ``20 a`` (deep overlap)."""
    return a * jp.exp(jp.minimum((r - d) / b, jp.log(20.0)))


def _anticipated(rel: jax.Array, dv: jax.Array, horizon: float):
    """Offset ``[..., 2]`` at the closest approach within ``horizon`` s of two walkers at
    offset ``rel`` closing at ``dv`` (own minus other velocity), and the unit direction to
    push along (that offset; the current one where they would meet head-on)."""
    dv2 = (dv**2).sum(-1)
    t = jp.clip(-(rel * dv).sum(-1) / jp.maximum(dv2, 1e-9), 0.0, horizon)
    fut = rel + dv * t[..., None]
    now = rel / jp.sqrt((rel**2).sum(-1, keepdims=True) + 1e-12)
    n = fut + 0.05 * now
    return fut, n / jp.sqrt((n**2).sum(-1, keepdims=True) + 1e-12), now


def social_force(layout: Layout, pos: jax.Array, vel: jax.Array, des: jax.Array,
                 robot_xy: jax.Array, robot_radius: float | jax.Array,
                 params: SocialForce = SOCIAL_FORCE) -> jax.Array:
    """Social-force acceleration ``[NP, 2]`` of pedestrians at ``pos``/``vel`` ``[NP, 2]``
    wanting ``des [NP, 2]``, around the active pedestrians, the robot (a still disc of
    ``robot_radius`` at ``robot_xy [2]``) and the active box / round obstacles.

    Pedestrian and robot repulsion act on the anticipated distance (closest approach within
    ``params.horizon`` at the current velocities), radially plus a ``side`` share turned
    +90 deg (both walkers of a head-on pair keep to their right).
    """
    p = params
    rot = lambda n: jp.stack([-n[..., 1], n[..., 0]], -1)
    acc = (des - vel) / p.tau
    # other pedestrians
    npd = pos.shape[0]
    fut, n, now = _anticipated(pos[:, None] - pos[None], vel[:, None] - vel[None], p.horizon)
    dist = jp.sqrt((fut**2).sum(-1) + 1e-12)
    other = layout.ped_on[None] & ~jp.eye(npd, dtype=bool)
    mag = jp.where(other, _repel(p.a_ped, p.b_ped, 2 * PED_RADIUS, dist), 0.0)
    acc += (mag[..., None] * (n + p.side * rot(now))).sum(1)
    # the robot
    fut, n, now = _anticipated(pos - robot_xy, vel, p.horizon)
    dist = jp.sqrt((fut**2).sum(-1) + 1e-12)
    mag = _repel(p.a_robot, p.b_robot, PED_RADIUS + robot_radius, dist)
    acc += mag[:, None] * (n + p.side * rot(now))
    # round obstacles (distance to the surface)
    rel = pos[:, None] - layout.round_pos[None]
    dist = jp.sqrt((rel**2).sum(-1) + 1e-12)
    n = rel / dist[..., None]
    mag = jp.where(layout.round_on[None], _repel(
        p.a_obs, p.b_obs, PED_RADIUS, dist - layout.round_radius[None]), 0.0)
    acc += (mag[..., None] * n).sum(1)
    # boxes (distance to the yawed footprint)
    dist, n = _box_away(layout, pos)
    mag = jp.where(layout.box_on[None], _repel(p.a_obs, p.b_obs, PED_RADIUS, dist), 0.0)
    return acc + (mag[..., None] * n).sum(1)


def move_pedestrians_reactive(layout: Layout, pos: jax.Array, vel: jax.Array, des: jax.Array,
                              robot_xy: jax.Array, robot_radius: float | jax.Array, dt: float,
                              params: SocialForce = SOCIAL_FORCE):
    """Advance reactive pedestrians by ``dt`` -> (pos, vel, des), all ``[NP, 2]``.

    ``des`` is the scripted velocity (``move_pedestrians``' one): it flips where the
    pedestrian reaches a wall of its box ``[ped_lo, ped_hi]``, as the scripted bounce does.
    ``vel`` follows the social force (``social_force``; semi-implicit Euler), capped at
    ``params.speed_cap`` x the desired speed; positions stay inside the box (the velocity
    component into a wall is reflected).
    """
    acc = social_force(layout, pos, vel, des, robot_xy, robot_radius, params)
    vel = vel + acc * dt
    cap = params.speed_cap * jp.linalg.norm(des, axis=-1, keepdims=True)
    speed = jp.linalg.norm(vel, axis=-1, keepdims=True)
    vel = vel * jp.minimum(1.0, cap / jp.maximum(speed, 1e-9))
    new = pos + vel * dt
    over = new > layout.ped_hi
    under = new < layout.ped_lo
    des = jp.where((over & (des > 0)) | (under & (des < 0)), -des, des)
    vel = jp.where((over & (vel > 0)) | (under & (vel < 0)), -vel, vel)
    return jp.clip(new, layout.ped_lo, layout.ped_hi), vel, des
