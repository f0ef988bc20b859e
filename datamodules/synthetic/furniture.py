"""Furniture and room fixtures built from boxes, cylinder mantles and disks.

Every builder takes a :class:`Ctx` and a pose (cx, cy, yaw) of its footprint centre in the
aligned room frame; local +y is the object's front. Labels are NYU40 ids (the 20 semantic
classes plus ids the benchmark ignores, such as 18 pillow, 29 box or 40 otherprop).
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np

from .geometry import CEILING, FLOOR, WALL, Surfaces
from .room import Room, footprint

# NYU40 ids
WALL_ID, FLOOR_ID, CABINET, BED, CHAIR, SOFA, TABLE, DOOR, WINDOW, BOOKSHELF = 1, 2, 3, 4, 5, 6, 7, 8, 9, 10
PICTURE, COUNTER, BLINDS, DESK, SHELVES, CURTAIN, DRESSER, PILLOW, MIRROR = 11, 12, 13, 14, 15, 16, 17, 18, 19
CLOTHES, CEILING_ID, BOOKS, FRIDGE, TV, PAPER, TOWEL, SHOWER_CURTAIN, BOX = 21, 22, 23, 24, 25, 26, 27, 28, 29
WHITEBOARD, NIGHTSTAND, TOILET, SINK, LAMP, BATHTUB, BAG, OTHERSTRUCT, OTHERFURN, OTHERPROP = (
    30, 32, 33, 34, 35, 36, 37, 38, 39, 40)

_RGB: dict[str, tuple[float, float, float]] = {
    "white": (0.92, 0.92, 0.9), "offwhite": (0.86, 0.84, 0.78), "beige": (0.8, 0.72, 0.58),
    "grey": (0.55, 0.55, 0.57), "lightgrey": (0.75, 0.75, 0.76), "darkgrey": (0.3, 0.3, 0.32),
    "black": (0.12, 0.12, 0.13), "lightwood": (0.74, 0.58, 0.4), "wood": (0.55, 0.38, 0.22),
    "darkwood": (0.33, 0.21, 0.13), "blue": (0.25, 0.35, 0.6), "lightblue": (0.6, 0.7, 0.85),
    "navy": (0.15, 0.18, 0.35), "red": (0.65, 0.2, 0.18), "green": (0.3, 0.5, 0.3),
    "olive": (0.5, 0.5, 0.3), "brown": (0.45, 0.32, 0.24), "orange": (0.85, 0.5, 0.2),
    "yellow": (0.88, 0.78, 0.35), "steel": (0.68, 0.69, 0.71), "teal": (0.2, 0.5, 0.5),
    "purple": (0.45, 0.3, 0.5), "pink": (0.85, 0.6, 0.65), "glass": (0.72, 0.8, 0.86),
    "terracotta": (0.72, 0.42, 0.3), "lightgreen": (0.65, 0.8, 0.6), "cream": (0.93, 0.89, 0.76),
    "sand": (0.8, 0.72, 0.55),
}
PALETTES: dict[str, tuple[str, ...]] = {
    "wall": ("white", "white", "offwhite", "offwhite", "beige", "lightgrey", "lightblue", "yellow", "pink",
             "grey"),
    "floor": ("lightwood", "wood", "darkwood", "grey", "darkgrey", "beige", "blue", "lightgrey", "white",
              "brown", "red", "offwhite"),
    "tile": ("white", "offwhite", "lightgrey", "beige", "grey"),
    "carpet": ("grey", "darkgrey", "blue", "beige", "navy", "brown", "red", "teal", "lightgrey"),
    "timber": ("lightwood", "wood", "darkwood", "brown", "beige"),
    "concrete": ("grey", "lightgrey", "darkgrey", "beige"),
    "wood": ("lightwood", "wood", "darkwood", "white", "black", "grey"),
    "fabric": ("grey", "darkgrey", "beige", "blue", "navy", "red", "green", "brown", "black", "olive",
               "teal", "purple", "lightgrey"),
    "sheet": ("white", "offwhite", "beige", "lightblue", "grey", "pink", "navy", "yellow"),
    "chair": ("black", "darkgrey", "grey", "blue", "red", "wood", "lightwood", "beige", "green", "white"),
    "ceramic": ("white", "white", "offwhite", "lightgrey"),
    "metal": ("steel", "lightgrey", "grey", "white", "black"),
    "door": ("lightwood", "wood", "darkwood", "white", "offwhite", "grey", "brown"),
    "counter": ("white", "lightgrey", "darkgrey", "black", "beige", "lightwood", "wood"),
    "curtain": ("white", "beige", "offwhite", "blue", "red", "green", "grey", "brown", "yellow", "purple"),
    "any": tuple(_RGB),
    # finishes (FINISHES): the materials buildings use by room function; they overlap on purpose
    "bath_tile": ("white", "white", "offwhite", "lightblue", "lightgrey", "beige", "teal"),
    "kitchen_floor": ("terracotta", "lightgrey", "beige", "white", "grey", "lightwood", "darkgrey"),
    "kitchen_wall": ("white", "offwhite", "cream", "yellow", "lightgreen"),
    "utility_tile": ("lightgrey", "grey", "white", "beige"),
    "warm_paint": ("offwhite", "cream", "beige", "pink", "lightblue", "yellow", "sand"),
    "home_floor": ("lightwood", "wood", "darkwood", "beige", "brown", "sand"),
    "office_carpet": ("grey", "darkgrey", "blue", "navy", "teal", "lightgrey"),
    "office_paint": ("white", "offwhite", "lightgrey", "lightgrey"),
    "school_paint": ("yellow", "lightgreen", "lightblue", "cream", "offwhite"),
    "lino": ("lightgrey", "beige", "green", "blue", "sand", "grey"),
    "library_floor": ("darkwood", "wood", "red", "green", "brown", "navy"),
    "library_wall": ("cream", "darkwood", "green", "red", "beige", "offwhite"),
    "rubber": ("black", "darkgrey", "blue", "red", "grey"),
    "stone": ("lightgrey", "beige", "white", "darkgrey", "sand"),
    "game_wall": ("red", "navy", "purple", "darkgrey", "yellow", "green", "orange"),
}

# Per recipe: (floor palette, wall palette) it tends to use. Materials go with room function as
# buildings are furnished (tiled bathrooms and kitchens, carpeted offices and bedrooms, wooden
# libraries, painted classrooms, rubber gym floors), but never always: shell() takes them most of
# the time and the generic palettes otherwise, the palettes share colours across types, and each
# space draws its own shade. Colour therefore says something about the type, not everything.
FINISHES: dict[str, tuple[str, str]] = {
    "apartment": ("home_floor", "warm_paint"), "bathroom": ("bath_tile", "bath_tile"),
    "bedroom": ("home_floor", "warm_paint"), "library": ("library_floor", "library_wall"),
    "classroom": ("lino", "school_paint"), "closet": ("carpet", "warm_paint"),
    "computer_cluster": ("office_carpet", "office_paint"), "conference_room": ("office_carpet", "office_paint"),
    "copy_room": ("lino", "office_paint"), "dining_room": ("timber", "warm_paint"),
    "game_room": ("carpet", "game_wall"), "gym": ("rubber", "wall"), "hallway": ("lino", "office_paint"),
    "kitchen": ("kitchen_floor", "kitchen_wall"), "laundry_room": ("utility_tile", "utility_tile"),
    "living_room": ("home_floor", "warm_paint"), "lobby": ("stone", "wall"),
    "office": ("office_carpet", "office_paint"), "stairs": ("concrete", "wall"),
    "storage": ("concrete", "concrete"), "misc": ("floor", "wall"),
}
FINISH_P = (0.75, 0.65)  # how often a space takes its type's floor / wall finish


class Ctx:
    """What a furnishing recipe works with: the room, the surfaces, and two random streams.

    ``rng`` belongs to the space (identical for every re-scan of it); ``srng`` to one scan, for
    what changes between visits (moved chairs, open doors, clutter that came and went)."""

    def __init__(self, room: Room, rng: np.random.Generator, srng: np.random.Generator) -> None:
        self.room, self.rng, self.srng = room, rng, srng
        self.s = Surfaces()
        self.fragment = False  # a badly covered scan (misc): the sensor loses much of the room
        light = np.array([*rng.normal(0, 0.4, 2), 1.0])  # the room's lighting, for shading
        self.light = light / np.linalg.norm(light)

    def u(self, a: float, b: float) -> float:
        return float(self.rng.uniform(a, b))

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)

    def n(self, a: int, b: int) -> int:
        return int(self.rng.integers(a, b + 1))

    def colour(self, palette: str, jitter: float = 0.05) -> np.ndarray:
        names = PALETTES.get(palette, (palette,))  # a palette or one colour name
        base = np.array(_RGB[names[self.rng.integers(len(names))]])
        return np.clip(base * self.rng.uniform(0.85, 1.1) + self.rng.normal(0, jitter, 3), 0.02, 1.0)

    def here(self, cx, cy, yaw, lx, ly) -> tuple[float, float]:
        """World xy of the point (lx, ly) in the frame of a pose."""
        c, s = np.cos(yaw), np.sin(yaw)
        return cx + c * lx - s * ly, cy + s * lx + c * ly

    @contextmanager
    def movable(self, p: float = 0.85):
        """Build an item that is there in only some visits (probability ``p``).

        The item is always built, so that the space's random stream stays the same for every
        re-scan; in visits where it is absent its surfaces are discarded."""
        was = self.s.muted
        self.s.muted = was or bool(self.srng.random() >= p)
        try:
            yield
        finally:
            self.s.muted = was


# --- the shell ------------------------------------------------------------------------------
def shell(ctx: Ctx, floor: str = "floor", wall: str = "wall") -> None:
    """Walls, floor and ceiling. ``floor``/``wall``: the palettes this type tends to use
    (FINISHES; some of the time: materials go with room function, no colour is unique to a type)."""
    room, s = ctx.room, ctx.s
    wall_colour = ctx.colour(wall if ctx.chance(FINISH_P[1]) else "wall", 0.03)
    floor_colour = ctx.colour(floor if ctx.chance(FINISH_P[0]) else "floor", 0.03)
    obj = s.new_obj()
    for i, w in enumerate(room.walls):
        o = np.array([w.p0[0], w.p0[1], 0.0])
        u = np.array([*(w.p1 - w.p0), 0.0])
        tint = np.clip(wall_colour * ctx.rng.uniform(0.93, 1.05), 0, 1)
        s.quad(o, u, np.array([0, 0, room.H]), WALL_ID, tint, obj, role=WALL, group=i)
    obj = s.new_obj()
    for x0, y0, x1, y1 in room.floor_rects:
        s.quad(np.array([x0, y0, 0.0]), np.array([x1 - x0, 0, 0]), np.array([0, y1 - y0, 0]), FLOOR_ID,
               floor_colour, obj, role=FLOOR)
        s.quad(np.array([x0, y0, room.H]), np.array([x1 - x0, 0, 0]), np.array([0, y1 - y0, 0]), CEILING_ID,
               ctx.colour("ceramic"), obj, role=CEILING, weight=0.5)


def partition(ctx: Ctx, x: float | None = None, y: float | None = None, span=(0.0, 1.0)) -> None:
    """An interior wall at x (or y) covering the fraction ``span`` of the room's other side."""
    room, s = ctx.room, ctx.s
    col = ctx.colour("wall", 0.03)
    obj = s.new_obj()
    if x is not None:
        a, b = span[0] * room.D, span[1] * room.D
        o, u = np.array([x, a, 0.0]), np.array([0.0, b - a, 0.0])
        rect = (x - 0.08, a, x + 0.08, b)
    else:
        a, b = span[0] * room.W, span[1] * room.W
        o, u = np.array([a, y, 0.0]), np.array([b - a, 0.0, 0.0])
        rect = (a, y - 0.08, b, y + 0.08)
    if not room.inside(rect, margin=-0.1):  # would run through the notch of an L-shaped plan
        return
    room.occupy(rect)
    for off in (-0.06, 0.06):
        shift = np.array([off, 0, 0]) if x is not None else np.array([0, off, 0])
        s.quad(o + shift, u, np.array([0, 0, room.H]), WALL_ID, col, obj, role=WALL, group=len(room.walls))


def door(ctx: Ctx, walls: list[int] | None = None, width: float | None = None) -> bool:
    room, s = ctx.room, ctx.s
    width = width if width is not None else ctx.u(0.8, 1.0)
    spot = room.opening_spot(ctx.rng, width, walls=walls)
    if spot is None:
        return False
    i, t0 = spot
    wall = room.walls[i]
    h = min(ctx.u(2.0, 2.2), room.H - 0.05)
    wall.openings.append((t0, t0 + width, 0.0, h, "door"))
    _cut(room, wall, t0, t0 + width, 0.0, h)
    mid = wall.point(t0 + width / 2, 0.45)
    room.occupy(footprint(mid[0], mid[1], width + 0.1, 0.9, wall.yaw))
    col, obj = ctx.colour("door"), s.new_obj()
    leaves = 2 if width > 1.3 else 1
    lw = width / leaves
    for k in range(leaves):
        if ctx.srng.random() < 0.4:  # open into the room, hinged at the jamb
            hinge_t = t0 if k == 0 else t0 + width
            side = 1 if k == 0 else -1
            hx, hy = wall.point(hinge_t + side * 0.02, lw / 2)
            s.box(hx, hy, 0.0, 0.04, lw, h, wall.yaw, DOOR, col, obj)
        else:
            cx, cy = wall.point(t0 + lw * (k + 0.5), -0.03)
            s.box(cx, cy, 0.0, lw, 0.04, h, wall.yaw, DOOR, col, obj, skip=("bottom", "back"))
    frame = ctx.colour("door")
    for t in (t0 - 0.03, t0 + width + 0.03):
        cx, cy = wall.point(t, 0.0)
        s.box(cx, cy, 0.0, 0.06, 0.06, h, wall.yaw, DOOR, frame, obj)
    return True


def window(ctx: Ctx, walls: list[int] | None = None, curtains: float = 0.3, blinds: float = 0.15) -> bool:
    room, s = ctx.room, ctx.s
    width = ctx.u(0.8, min(2.6, max(0.9, 0.5 * max(w.length for w in room.walls))))
    spot = room.opening_spot(ctx.rng, width, walls=walls)
    if spot is None:
        return False
    i, t0 = spot
    wall = room.walls[i]
    z0 = ctx.u(0.5, 1.0)
    z1 = min(room.H - 0.15, z0 + ctx.u(0.9, 1.6))
    wall.openings.append((t0, t0 + width, z0, z1, "window"))
    _cut(room, wall, t0, t0 + width, z0, z1)
    obj = s.new_obj()
    glass = np.clip(ctx.colour("any", 0.1) * 0.4 + np.array(_RGB["glass"]) * 0.6, 0, 1)
    o = np.array([*wall.point(t0, -0.05), z0])
    s.quad(o, np.array([*(wall.direction * width), 0]), np.array([0, 0, z1 - z0]), WINDOW, glass, obj,
           weight=0.25)
    frame = ctx.colour("metal")
    for t in (t0, t0 + width):
        cx, cy = wall.point(t, -0.02)
        s.box(cx, cy, z0, 0.05, 0.06, z1 - z0, wall.yaw, WINDOW, frame, obj)
    for z in (z0, z1 - 0.05):
        cx, cy = wall.point(t0 + width / 2, -0.02)
        s.box(cx, cy, z, width, 0.08 if z == z0 else 0.06, 0.05, wall.yaw, WINDOW, frame, obj)
    if ctx.chance(curtains):
        col, obj = ctx.colour("curtain"), s.new_obj()
        top = min(room.H - 0.05, z1 + 0.15)
        bottom = 0.02 if ctx.chance(0.6) else z0 - 0.1
        pw = ctx.u(0.25, 0.6) * width
        for a in (t0 - 0.1, t0 + width + 0.1 - pw):
            o = np.array([*wall.point(a, 0.1), bottom])
            s.quad(o, np.array([*(wall.direction * pw), 0]), np.array([0, 0, top - bottom]), CURTAIN, col,
                   obj, wave=(0.03, pw / 0.15))
    elif ctx.chance(blinds):
        o = np.array([*wall.point(t0, 0.05), z0 + 0.3 * (z1 - z0)])
        s.quad(o, np.array([*(wall.direction * width), 0]), np.array([0, 0, 0.7 * (z1 - z0)]), BLINDS,
               ctx.colour("ceramic"), s.new_obj(), wave=(0.01, 20.0))
    return True


def _cut(room: Room, wall, t0, t1, z0, z1) -> None:
    a, b = wall.point(t0, -0.08), wall.point(t1, 0.08)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    room.cutouts.append((lo[0], lo[1], z0, hi[0], hi[1], z1))


def on_wall(ctx: Ctx, label: int, w: float, h: float, z0: float, colour=None, walls=None) -> bool:
    """A flat item hanging on a wall (picture, whiteboard, mirror, TV), clear of openings."""
    room = ctx.room
    walls = walls if walls is not None else range(len(room.walls))
    cand = [i for i in walls if room.walls[i].length > w + 0.3]
    for _ in range(20 if cand else 0):
        wall = room.walls[cand[ctx.rng.integers(len(cand))]]
        t = ctx.u(w / 2 + 0.1, wall.length - w / 2 - 0.1)
        if any(a < t + w / 2 and t - w / 2 < b and za < z0 + h and z0 < zb
               for a, b, za, zb, _ in wall.openings):
            continue
        wall.openings.append((t - w / 2, t + w / 2, z0, z0 + h, "hung"))
        cx, cy = wall.point(t, 0.015)
        col = colour if colour is not None else ctx.colour("any", 0.1)
        ctx.s.box(cx, cy, z0, w, 0.03, h, wall.yaw, label, col, ctx.s.new_obj(), skip=("bottom", "back"))
        return True
    return False


# --- seating ----------------------------------------------------------------------------------
def chair(ctx: Ctx, cx, cy, yaw, style: str | None = None, colour=None, jitter: float = 0.08) -> None:
    with ctx.movable(0.93):
        _chair(ctx, cx, cy, yaw, style, colour, jitter)


def _chair(ctx: Ctx, cx, cy, yaw, style, colour, jitter) -> None:
    s, rng = ctx.s, ctx.rng
    cx, cy = cx + ctx.srng.normal(0, jitter), cy + ctx.srng.normal(0, jitter)
    yaw = yaw + ctx.srng.normal(0, 2.5 * jitter)
    style = style or ("office", "wood", "arm", "stool")[rng.choice(4, p=(0.4, 0.4, 0.12, 0.08))]
    col = colour if colour is not None else ctx.colour("chair")
    obj = s.new_obj()
    if style == "arm":
        w = ctx.u(0.7, 0.9)
        s.box(cx, cy, 0.0, w, 0.8, 0.42, yaw, CHAIR, col, obj, solid=False)
        bx, by = ctx.here(cx, cy, yaw, 0, -0.32)
        s.box(bx, by, 0.42, w, 0.16, 0.4, yaw, CHAIR, col, obj)
        for sx in (-1, 1):
            ax, ay = ctx.here(cx, cy, yaw, sx * (w / 2 - 0.07), 0.05)
            s.box(ax, ay, 0.42, 0.14, 0.6, 0.2, yaw, CHAIR, col, obj)
        return
    w, seat = ctx.u(0.42, 0.52), ctx.u(0.42, 0.5)
    if style == "stool":
        s.tube(cx, cy, 0.0, 0.6, 0.03, CHAIR, ctx.colour("metal"), obj, top=False)
        s.tube(cx, cy, 0.6, 0.65, 0.18, CHAIR, col, obj)
        return
    s.box(cx, cy, seat - 0.05, w, w, 0.05, yaw, CHAIR, col, obj, skip=())
    bx, by = ctx.here(cx, cy, yaw, 0, -w / 2 + 0.03)
    s.box(bx, by, seat + 0.05, w, 0.05, ctx.u(0.35, 0.55), yaw, CHAIR, col, obj, skip=())
    if style == "office":
        metal = ctx.colour("metal")
        s.tube(cx, cy, 0.08, seat - 0.05, 0.03, CHAIR, metal, obj, top=False)
        for a in np.arange(5) * 2 * np.pi / 5:
            lx, ly = ctx.here(cx, cy, yaw + a, 0, 0.15)
            s.box(lx, ly, 0.03, 0.04, 0.3, 0.05, yaw + a, CHAIR, metal, obj)
    else:
        for sx in (-1, 1):
            for sy in (-1, 1):
                lx, ly = ctx.here(cx, cy, yaw, sx * (w / 2 - 0.03), sy * (w / 2 - 0.03))
                s.box(lx, ly, 0.0, 0.035, 0.035, seat - 0.05, yaw, CHAIR, col, obj)


def sofa(ctx: Ctx, cx, cy, yaw, w: float, d: float = 0.9, colour=None, label: int = SOFA) -> None:
    s = ctx.s
    col = colour if colour is not None else ctx.colour("fabric")
    obj = s.new_obj()
    seat = ctx.u(0.38, 0.46)
    s.box(cx, cy, 0.0, w, d, seat, yaw, label, col, obj, solid=True)
    bx, by = ctx.here(cx, cy, yaw, 0, -d / 2 + 0.1)
    s.box(bx, by, seat, w, 0.2, ctx.u(0.3, 0.45), yaw, label, col, obj)
    for sx in (-1, 1):
        ax, ay = ctx.here(cx, cy, yaw, sx * (w / 2 - 0.08), 0.05)
        s.box(ax, ay, seat, 0.16, d - 0.1, ctx.u(0.15, 0.25), yaw, label, col, obj)
    for k in range(ctx.n(0, 3)):
        px, py = ctx.here(cx, cy, yaw, ctx.u(-w / 2 + 0.3, w / 2 - 0.3), -d / 2 + 0.3)
        s.box(px, py, seat, 0.4, 0.15, 0.35, yaw + ctx.u(-0.3, 0.3), PILLOW, ctx.colour("any"), s.new_obj())


def table(ctx: Ctx, cx, cy, yaw, w, d, h=0.74, label: int = TABLE, round_: bool = False, colour=None) -> None:
    s = ctx.s
    col = colour if colour is not None else ctx.colour("wood")
    obj = s.new_obj()
    if round_:
        r = w / 2
        s.tube(cx, cy, h - 0.04, h, r, label, col, obj)
        s.tube(cx, cy, 0.0, h - 0.04, 0.05, label, col, obj, top=False)
        s.tube(cx, cy, 0.0, 0.03, r * 0.5, label, col, obj)
        return
    s.box(cx, cy, h - 0.04, w, d, 0.04, yaw, label, col, obj, skip=())
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx, ly = ctx.here(cx, cy, yaw, sx * (w / 2 - 0.06), sy * (d / 2 - 0.06))
            s.box(lx, ly, 0.0, 0.05, 0.05, h - 0.04, yaw, label, col, obj)


def desk(ctx: Ctx, cx, cy, yaw, w, d, h=0.75, colour=None, monitor: float = 0.6) -> None:
    s = ctx.s
    col = colour if colour is not None else ctx.colour("wood")
    obj = s.new_obj()
    s.box(cx, cy, h - 0.03, w, d, 0.03, yaw, DESK, col, obj, skip=())
    if ctx.chance(0.5):  # panel ends
        for sx in (-1, 1):
            lx, ly = ctx.here(cx, cy, yaw, sx * (w / 2 - 0.015), 0)
            s.box(lx, ly, 0.0, 0.03, d, h - 0.03, yaw, DESK, col, obj)
    else:  # drawer pedestal and legs
        px, py = ctx.here(cx, cy, yaw, w / 2 - 0.22, 0)
        s.box(px, py, 0.0, 0.4, d - 0.05, h - 0.03, yaw, DESK, col, obj)
        for sy in (-1, 1):
            lx, ly = ctx.here(cx, cy, yaw, -w / 2 + 0.04, sy * (d / 2 - 0.04))
            s.box(lx, ly, 0.0, 0.04, 0.04, h - 0.03, yaw, DESK, col, obj)
    if ctx.chance(monitor):
        mx, my = ctx.here(cx, cy, yaw, ctx.u(-0.2, 0.2) * w, -d / 2 + 0.2)
        s.box(mx, my, h + 0.1, ctx.u(0.45, 0.65), 0.05, ctx.u(0.3, 0.4), yaw, OTHERPROP, ctx.colour("metal"),
              s.new_obj())
        s.box(mx, my, h, 0.08, 0.08, 0.1, yaw, OTHERPROP, ctx.colour("metal"), s.new_obj())
    if ctx.chance(0.5):
        clutter_on(ctx, cx, cy, yaw, w, d, h, ctx.n(1, 3))


def bed(ctx: Ctx, cx, cy, yaw, w, length) -> None:
    """Headboard at the back (local -y)."""
    s = ctx.s
    frame, sheet = ctx.colour("wood"), ctx.colour("sheet")
    obj = s.new_obj()
    base = ctx.u(0.25, 0.4)
    s.box(cx, cy, 0.0, w, length, base, yaw, BED, frame, obj, solid=True)
    top = base + ctx.u(0.18, 0.3)
    s.box(cx, cy, base, w - 0.04, length - 0.04, top - base, yaw, BED, sheet, obj, skip=("bottom",))
    hx, hy = ctx.here(cx, cy, yaw, 0, -length / 2 + 0.03)
    s.box(hx, hy, 0.0, w + 0.04, 0.06, top + ctx.u(0.3, 0.7), yaw, BED, frame, obj)
    for k in range(1 if w < 1.2 else 2):
        px, py = ctx.here(cx, cy, yaw, (k - (0 if w < 1.2 else 0.5)) * w / 2, -length / 2 + 0.3)
        s.box(px, py, top, min(0.6, w / 2 - 0.05) if w >= 1.2 else 0.6, 0.4, 0.14, yaw, PILLOW,
              ctx.colour("sheet"), s.new_obj())
    with ctx.movable(0.3):
        px, py = ctx.here(cx, cy, yaw, ctx.u(-0.3, 0.3) * w, ctx.u(0, 0.3) * length)
        s.box(px, py, top, 0.5, 0.4, 0.12, ctx.u(0, 3), CLOTHES, ctx.colour("any"), s.new_obj())


# --- storage ----------------------------------------------------------------------------------
def cabinet(ctx: Ctx, cx, cy, yaw, w, d, h, label: int = CABINET, colour=None, z0: float = 0.0) -> None:
    col = colour if colour is not None else ctx.colour("wood")
    obj = ctx.s.new_obj()
    ctx.s.box(cx, cy, z0, w, d, h, yaw, label, col, obj, solid=z0 == 0.0, skip=("bottom", "back"))
    if h > 0.5 and ctx.chance(0.6):  # handles / door gap shading
        hx, hy = ctx.here(cx, cy, yaw, 0, d / 2 + 0.01)
        ctx.s.box(hx, hy, z0 + 0.05, 0.01, 0.02, h - 0.1, yaw, label, col * 0.7, obj, skip=("bottom", "back"))


def bookshelf(ctx: Ctx, cx, cy, yaw, w, d, h, label: int = BOOKSHELF, books: float = 0.8,
              double: bool = False) -> None:
    s = ctx.s
    col = ctx.colour("wood")
    obj = s.new_obj()
    for sx in (-1, 1):
        lx, ly = ctx.here(cx, cy, yaw, sx * (w / 2 - 0.01), 0)
        s.box(lx, ly, 0.0, 0.02, d, h, yaw, label, col, obj)
    s.box(cx, cy, 0.0, w, d, 0.08, yaw, label, col, obj)
    if not double:
        bx, by = ctx.here(cx, cy, yaw, 0, -d / 2 + 0.01)
        s.box(bx, by, 0.0, w, 0.02, h, yaw, label, col, obj, skip=("bottom", "back"))
    shelves = max(2, int(h / ctx.u(0.3, 0.4)))
    for k in range(1, shelves + 1):
        z = k * h / shelves - 0.02
        s.box(cx, cy, z, w - 0.04, d, 0.02, yaw, label, col, obj, skip=("bottom",))
        if k < shelves + (0 if h > 1.5 else 1) and ctx.chance(books):
            fill = ctx.u(0.4, 0.95)
            for side in ((-1, 1) if double else (-1,)):
                bx, by = ctx.here(cx, cy, yaw, -w / 2 + 0.02 + fill * (w - 0.04) / 2, side * d / 4)
                s.box(bx, by, z - h / shelves + 0.04, fill * (w - 0.04), d / (2 if double else 1.3) - 0.02,
                      ctx.u(0.18, 0.26), yaw, label if ctx.chance(0.75) else BOOKS, ctx.colour("any", 0.15),
                      s.new_obj())
    lo = ctx.here(cx, cy, yaw, -w / 2, -d / 2)
    hi = ctx.here(cx, cy, yaw, w / 2, d / 2)
    s.solids.append((min(lo[0], hi[0]), min(lo[1], hi[1]), 0.0, max(lo[0], hi[0]), max(lo[1], hi[1]), h))


def counter_run(ctx: Ctx, cx, cy, yaw, w, d=0.62, sink: float = 0.0, upper: float = 0.0, stove: float = 0.0,
                base_label: int = CABINET) -> None:
    """Base cabinets with a counter top along a wall, optionally with sink, hob and wall cabinets."""
    s = ctx.s
    body, top_col = ctx.colour("wood"), ctx.colour("counter")
    h = ctx.u(0.86, 0.92)
    cabinet(ctx, cx, cy, yaw, w, d - 0.04, h - 0.04, label=base_label, colour=body)
    tx, ty = ctx.here(cx, cy, yaw, 0, 0.02)
    s.box(tx, ty, h - 0.04, w, d, 0.04, yaw, COUNTER, top_col, s.new_obj(), skip=("back",))
    if ctx.chance(sink):
        sx, sy = ctx.here(cx, cy, yaw, ctx.u(-0.3, 0.3) * w, 0.0)
        obj = s.new_obj()
        s.box(sx, sy, h, ctx.u(0.45, 0.7), 0.42, 0.04, yaw, SINK, ctx.colour("metal"), obj, skip=())
        fx, fy = ctx.here(sx, sy, yaw, 0, -0.25)
        s.tube(fx, fy, h, h + 0.3, 0.02, SINK, ctx.colour("metal"), obj)
    if ctx.chance(stove) and w > 1.4:
        ox, oy = ctx.here(cx, cy, yaw, ctx.u(-0.35, 0.35) * w, 0.0)
        s.box(ox, oy, h, 0.6, 0.55, 0.03, yaw, OTHERPROP, ctx.colour("metal"), s.new_obj())
    if ctx.chance(upper):
        z0 = ctx.u(1.4, 1.55)
        ux, uy = ctx.here(cx, cy, yaw, 0, -d / 2 + 0.18)
        cabinet(ctx, ux, uy, yaw, w * ctx.u(0.6, 1.0), 0.35, min(0.75, ctx.room.H - z0 - 0.1), colour=body,
                z0=z0)
    clutter_on(ctx, cx, cy, yaw, w, d, h, ctx.n(0, max(1, int(w))))


def fridge(ctx: Ctx, cx, cy, yaw, mini: bool = False) -> None:
    w, d, h = (0.5, 0.5, 0.85) if mini else (ctx.u(0.65, 0.9), 0.72, ctx.u(1.7, 1.95))
    ctx.s.box(cx, cy, 0.0, w, d, h, yaw, FRIDGE, ctx.colour("metal"), ctx.s.new_obj(), solid=True)


# --- bathroom ---------------------------------------------------------------------------------
def toilet(ctx: Ctx, cx, cy, yaw) -> None:
    """Footprint 0.45 x 0.7, tank at the back."""
    s = ctx.s
    col, obj = ctx.colour("ceramic", 0.02), s.new_obj()
    tx, ty = ctx.here(cx, cy, yaw, 0, -0.25)
    s.box(tx, ty, 0.38, 0.45, 0.2, 0.38, yaw, TOILET, col, obj, skip=())
    bx, by = ctx.here(cx, cy, yaw, 0, 0.05)
    s.tube(bx, by, 0.2, 0.4, 0.2, TOILET, col, obj)
    s.tube(bx, by, 0.0, 0.2, 0.13, TOILET, col, obj, top=False)


def vanity(ctx: Ctx, cx, cy, yaw, w, pedestal: bool = False) -> None:
    s = ctx.s
    basin = ctx.colour("ceramic", 0.02)
    if pedestal:
        obj = s.new_obj()
        s.tube(cx, cy, 0.0, 0.75, 0.08, SINK, basin, obj, top=False)
        s.box(cx, cy, 0.75, 0.55, 0.45, 0.12, yaw, SINK, basin, obj)
    else:
        cabinet(ctx, cx, cy, yaw, w, 0.5, 0.8)
        s.box(cx, cy, 0.8, w, 0.52, 0.04, yaw, COUNTER if ctx.chance(0.5) else SINK, ctx.colour("counter"),
              s.new_obj(), skip=("back",))
        sx, sy = ctx.here(cx, cy, yaw, 0, 0.02)
        s.tube(sx, sy, 0.78, 0.86, 0.2, SINK, basin, s.new_obj())
    if ctx.chance(0.8):
        mx, my = ctx.here(cx, cy, yaw, 0, -0.25 if pedestal else -0.27)
        s.box(mx, my, 1.1, min(w, 0.8), 0.02, ctx.u(0.6, 0.9), yaw, MIRROR, ctx.colour("glass", 0.08),
              s.new_obj(), skip=("bottom", "back"))


def bathtub(ctx: Ctx, cx, cy, yaw, w, d, curtain: float = 0.7) -> None:
    s = ctx.s
    col, obj = ctx.colour("ceramic", 0.02), s.new_obj()
    h = ctx.u(0.5, 0.6)
    for sy in (-1, 1):
        x, y = ctx.here(cx, cy, yaw, 0, sy * (d / 2 - 0.04))
        s.box(x, y, 0.0, w, 0.08, h, yaw, BATHTUB, col, obj)
    for sx in (-1, 1):
        x, y = ctx.here(cx, cy, yaw, sx * (w / 2 - 0.04), 0)
        s.box(x, y, 0.0, 0.08, d - 0.16, h, yaw, BATHTUB, col, obj)
    s.box(cx, cy, 0.0, w - 0.16, d - 0.16, 0.12, yaw, BATHTUB, col, obj)
    lo, hi = ctx.here(cx, cy, yaw, -w / 2, -d / 2), ctx.here(cx, cy, yaw, w / 2, d / 2)
    s.solids.append((min(lo[0], hi[0]), min(lo[1], hi[1]), 0.0, max(lo[0], hi[0]), max(lo[1], hi[1]), h))
    if ctx.chance(curtain):
        shower_curtain(ctx, cx, cy, yaw, w, d / 2 - 0.02, h)


def shower_curtain(ctx: Ctx, cx, cy, yaw, w, front: float, z0: float) -> None:
    cover = float(np.clip(ctx.srng.uniform(0.3, 1.1), 0.3, 1.0))  # drawn differently per visit
    x, y = ctx.here(cx, cy, yaw, -w / 2, front)
    c, s_ = np.cos(yaw), np.sin(yaw)
    o = np.array([x, y, z0 + 0.05])
    ctx.s.quad(o, np.array([c, s_, 0]) * w * cover, np.array([0, 0, ctx.u(1.4, 1.7)]), SHOWER_CURTAIN,
               ctx.colour("curtain"), ctx.s.new_obj(), wave=(0.04, w * cover / 0.12))


def shower(ctx: Ctx, cx, cy, yaw, w) -> None:
    s = ctx.s
    s.box(cx, cy, 0.0, w, w, 0.08, yaw, OTHERSTRUCT, ctx.colour("ceramic"), s.new_obj(), solid=True)
    if ctx.chance(0.6):
        shower_curtain(ctx, cx, cy, yaw, w, w / 2, 0.08)
    else:  # glass screen: few, bright returns
        x, y = ctx.here(cx, cy, yaw, -w / 2, w / 2)
        c, s_ = np.cos(yaw), np.sin(yaw)
        s.quad(np.array([x, y, 0.08]), np.array([c, s_, 0]) * w, np.array([0, 0, 1.9]), OTHERSTRUCT,
               ctx.colour("glass"), s.new_obj(), weight=0.15)


# --- appliances, equipment, clutter -----------------------------------------------------------
def machine(ctx: Ctx, cx, cy, yaw, w, d, h, label: int = OTHERFURN, colour=None, z0: float = 0.0) -> None:
    """A boxy appliance (washer, dryer, copier, vending machine, arcade cabinet)."""
    s = ctx.s
    col = colour if colour is not None else ctx.colour("metal")
    obj = s.new_obj()
    s.box(cx, cy, z0, w, d, h, yaw, label, col, obj, solid=z0 == 0.0)
    px, py = ctx.here(cx, cy, yaw, 0, -d / 2 + 0.08)
    s.box(px, py, z0 + h, w, 0.12, 0.08, yaw, label, col * 0.8, obj)


def treadmill(ctx: Ctx, cx, cy, yaw) -> None:
    s = ctx.s
    col, obj = ctx.colour("metal"), s.new_obj()
    s.box(cx, cy, 0.0, 0.8, 1.9, 0.22, yaw, OTHERFURN, ctx.colour("fabric") * 0.4, obj, solid=True)
    for sx in (-1, 1):
        x, y = ctx.here(cx, cy, yaw, sx * 0.35, 0.8)
        s.box(x, y, 0.2, 0.06, 0.06, 1.05, yaw, OTHERFURN, col, obj)
    x, y = ctx.here(cx, cy, yaw, 0, 0.85)
    s.box(x, y, 1.2, 0.8, 0.25, 0.2, yaw, OTHERFURN, col, obj)


def weight_bench(ctx: Ctx, cx, cy, yaw) -> None:
    s = ctx.s
    obj = s.new_obj()
    s.box(cx, cy, 0.35, 0.32, 1.2, 0.1, yaw, OTHERFURN, ctx.colour("fabric"), obj, skip=())
    for sy in (-1, 1):
        x, y = ctx.here(cx, cy, yaw, 0, sy * 0.5)
        s.box(x, y, 0.0, 0.3, 0.06, 0.35, yaw, OTHERFURN, ctx.colour("metal"), obj)
    if ctx.chance(0.6):  # rack uprights and bar
        metal = ctx.colour("metal")
        for sx in (-1, 1):
            x, y = ctx.here(cx, cy, yaw, sx * 0.55, -0.45)
            s.box(x, y, 0.0, 0.06, 0.06, 1.2, yaw, OTHERFURN, metal, obj)
        x, y = ctx.here(cx, cy, yaw, 0, -0.45)
        s.box(x, y, 1.1, 1.6, 0.04, 0.04, yaw, OTHERPROP, metal, obj, skip=())


def clutter_on(ctx: Ctx, cx, cy, yaw, w, d, h, k: int) -> None:
    """Small props on a surface: ignored labels (otherprop, box, books, paper, lamp, bag)."""
    for _ in range(k):
        with ctx.movable(0.8):
            lx, ly = ctx.u(-0.4, 0.4) * w, ctx.u(-0.4, 0.4) * d
            x, y = ctx.here(cx, cy, yaw, lx, ly)
            label = (OTHERPROP, OTHERPROP, BOX, BOOKS, PAPER, LAMP, BAG)[ctx.rng.integers(7)]
            ctx.s.box(x, y, h, ctx.u(0.08, 0.35), ctx.u(0.08, 0.3), ctx.u(0.03, 0.3), ctx.u(0, 3), label,
                      ctx.colour("any", 0.1), ctx.s.new_obj())


def floor_clutter(ctx: Ctx, k: int, labels=(OTHERPROP, BOX, BAG, OTHERPROP, LAMP), size=(0.15, 0.5),
                  region=None) -> None:
    """Props on the floor (bins, boxes, bags, plants, floor lamps)."""
    for _ in range(k):
        w, d = ctx.u(*size), ctx.u(*size)
        spot = ctx.room.free_spot(ctx.rng, w, d, region=region, tries=8)
        if spot is None:
            continue
        label = labels[ctx.rng.integers(len(labels))]
        h = ctx.u(0.2, 0.9) if label != LAMP else ctx.u(1.2, 1.7)
        col = ctx.colour("any", 0.1)
        with ctx.movable(0.8):
            if ctx.chance(0.4):
                ctx.s.tube(spot[0], spot[1], 0.0, h, min(w, d) / 2, label, col, ctx.s.new_obj())
            else:
                ctx.s.box(spot[0], spot[1], 0.0, w, d, h, spot[2] + ctx.u(-0.3, 0.3), label, col,
                          ctx.s.new_obj())


def rug(ctx: Ctx, cx, cy, yaw, w, d) -> None:
    ctx.s.box(cx, cy, 0.0, w, d, 0.015, yaw, OTHERPROP, ctx.colour("fabric"), ctx.s.new_obj())


def column(ctx: Ctx, cx, cy, r: float) -> None:
    ctx.s.tube(cx, cy, 0.0, ctx.room.H, r, OTHERSTRUCT, ctx.colour("wall"), ctx.s.new_obj(), top=False)
    ctx.room.occupy((cx - r, cy - r, cx + r, cy + r))

