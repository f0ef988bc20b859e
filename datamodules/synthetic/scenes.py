"""The 21 scene types: frequency, room shape prior and furnishing recipe of each.

Recipes share building blocks (a desk with its chair, a table with chairs around it, a seating
group, a counter run, ...) so that most objects occur in several types; what differs is room
size and shape, which blocks occur, how many, and how they are arranged.
"""
from __future__ import annotations

import numpy as np

from . import furniture as f
from .furniture import Ctx
from .room import Room, footprint

HALF_PI = np.pi / 2

# Relative frequency per ScanNet id (ScanNet v2 train+val has roughly these counts of 1513 scans).
FREQUENCY: dict[int, float] = {
    1: 50, 2: 220, 3: 250, 4: 60, 5: 25, 6: 15, 7: 12, 8: 60, 9: 35, 10: 20, 11: 10,
    12: 8, 13: 50, 14: 120, 15: 30, 16: 200, 17: 20, 18: 230, 19: 18, 20: 35, 21: 40,
}


# --- room and building blocks --------------------------------------------------------------
def start(rng, srng, kind: str, w, d, h, *, l_shape=0.0, doors=(1, 1), windows=(0, 1), curtains=0.3,
          blinds=0.15, door_width=None, notch=None) -> Ctx:
    """The room of a recipe: footprint, height, shell in the finishes of its ``kind``
    (furniture.FINISHES), doors and windows."""
    W, D = float(rng.uniform(*w)), float(rng.uniform(*d))
    if rng.random() < 0.5 and notch is None:  # a given notch fixes the orientation
        W, D = D, W
    H = float(rng.uniform(*h))
    if notch is None and rng.random() < l_shape:
        nx, ny = W * rng.uniform(0.3, 0.55), D * rng.uniform(0.3, 0.55)
        right, top = rng.random() < 0.5, rng.random() < 0.5
        x0 = W - nx if right else 0.0
        y0 = D - ny if top else 0.0
        notch = (x0, y0, x0 + nx, y0 + ny)
    ctx = Ctx(Room(W, D, H, notch), rng, srng)
    f.shell(ctx, *f.FINISHES[kind])
    for _ in range(int(rng.integers(doors[0], doors[1] + 1))):
        f.door(ctx, width=door_width)
    for _ in range(int(rng.integers(windows[0], windows[1] + 1))):
        f.window(ctx, curtains=curtains, blinds=blinds)
    return ctx


def wall_spot(ctx: Ctx, w, d, h, **kw):
    return ctx.room.wall_spot(ctx.rng, w, d, h, **kw)


def put(ctx: Ctx, x, y, w, d, yaw=0.0) -> bool:
    """Claim the floor under an item placed by a group, if free."""
    r = footprint(x, y, w, d, yaw) if abs(np.sin(2 * yaw)) < 0.1 else footprint(x, y, max(w, d), max(w, d), 0)
    if ctx.room.free(r):
        ctx.room.occupy(r)
        return True
    return False


def chairs_around(ctx: Ctx, cx, cy, yaw, w, d, *, spacing=0.7, ends=True, style=None, gap=0.3, sides=(1, -1)):
    style = style or ("office", "wood", "wood")[ctx.rng.integers(3)]
    colour = ctx.colour("chair")
    for side in sides:
        k = max(1, int((w - 0.2) / spacing))
        for i in range(k):
            lx = (i - (k - 1) / 2) * (w - 0.2) / k
            x, y = ctx.here(cx, cy, yaw, lx, side * (d / 2 + gap))
            f.chair(ctx, x, y, yaw + (np.pi if side > 0 else 0.0), style, colour)
    if ends:
        for side in (1, -1):
            x, y = ctx.here(cx, cy, yaw, side * (w / 2 + gap), 0)
            f.chair(ctx, x, y, yaw + side * HALF_PI, style, colour)


def chairs_round(ctx: Ctx, cx, cy, r, n, style=None):
    style = style or ("office", "wood", "wood")[ctx.rng.integers(3)]
    colour = ctx.colour("chair")
    a0 = ctx.u(0, 2 * np.pi)
    for k in range(n):
        a = a0 + 2 * np.pi * k / n
        x, y = cx + (r + 0.3) * np.cos(a), cy + (r + 0.3) * np.sin(a)
        f.chair(ctx, x, y, a + HALF_PI, style, colour)


def table_set(ctx: Ctx, w=(1.2, 2.0), d=(0.8, 1.0), round_=0.3, region=None, h=0.74, spacing=0.7,
              label=f.TABLE, clutter=1):
    is_round = ctx.chance(round_)
    tw, td = (ctx.u(0.8, 1.3),) * 2 if is_round else (ctx.u(*w), ctx.u(*d))
    for shrink in (1.0, 0.85, 0.7):  # a smaller table where the drawn one does not fit
        spot = ctx.room.free_spot(ctx.rng, tw * shrink, td * shrink, region=region, margin=0.65,
                                  yaws=(0.0, HALF_PI))
        if spot is not None:
            tw, td = tw * shrink, td * shrink
            break
    else:
        return False
    f.table(ctx, *spot, tw, td, h, label=label, round_=is_round)
    if is_round:
        chairs_round(ctx, spot[0], spot[1], tw / 2, ctx.n(2, 5))
    else:
        chairs_around(ctx, *spot, tw, td, spacing=spacing, ends=td > 0.75 and ctx.chance(0.5))
    if clutter:
        f.clutter_on(ctx, *spot, tw, td, h, ctx.n(0, 2 * clutter))
    return True


def desk_station(ctx: Ctx, region=None, w=(1.0, 1.8), monitor=0.6, chair=0.9):
    dw, dd = ctx.u(*w), ctx.u(0.6, 0.8)
    spot = wall_spot(ctx, dw, dd, 0.8, reserve=0.8, region=region)
    if spot is None:
        return False
    f.desk(ctx, *spot, dw, dd, monitor=monitor)
    if ctx.chance(chair):
        x, y = ctx.here(*spot, ctx.u(-0.2, 0.2) * dw, dd / 2 + 0.3)
        f.chair(ctx, x, y, spot[2] + np.pi, "office" if ctx.chance(0.7) else None)
    return True


def seating(ctx: Ctx, region=None, free=False, coffee=0.8, arm=0.5, wide=(1.6, 2.5)):
    """Sofa (against a wall, or free-standing) with coffee table and armchairs facing it."""
    sw = ctx.u(*wide)
    if free:
        spot = ctx.room.free_spot(ctx.rng, sw + 0.2, 2.2, region=region, margin=0.3)
        if spot is None:
            return False
        cx, cy, yaw = spot
        cx, cy = ctx.here(cx, cy, yaw, 0, -0.65)
    else:
        spot = wall_spot(ctx, sw, 0.9, 1.0, reserve=1.3, region=region)
        if spot is None:
            return False
        cx, cy, yaw = spot
    f.sofa(ctx, cx, cy, yaw, sw)
    if ctx.chance(coffee):
        tw, td = ctx.u(0.8, 1.3), ctx.u(0.5, 0.7)
        x, y = ctx.here(cx, cy, yaw, 0, 0.45 + 0.4 + td / 2)
        f.table(ctx, x, y, yaw, tw, td, ctx.u(0.35, 0.5))
        f.clutter_on(ctx, x, y, yaw, tw, td, 0.45, ctx.n(0, 2))
    if free and ctx.chance(0.5):  # a second sofa opposite
        x, y = ctx.here(cx, cy, yaw, 0, 2.1)
        if put(ctx, x, y, sw, 0.9, yaw):
            f.sofa(ctx, x, y, yaw + np.pi, sw)
    for side in (-1, 1):
        if ctx.chance(arm):
            x, y = ctx.here(cx, cy, yaw, side * (sw / 2 + 0.55), 1.0)
            if put(ctx, x, y, 0.85, 0.85):
                f.chair(ctx, x, y, yaw + side * HALF_PI, "arm")  # facing the table
    return True


def tv_unit(ctx: Ctx, region=None):
    w = ctx.u(1.0, 1.9)
    spot = wall_spot(ctx, w, 0.45, 1.3, region=region, reserve=0.6)
    if spot is None:
        return False
    h = ctx.u(0.4, 0.7)
    f.cabinet(ctx, *spot, w, 0.45, h)
    x, y = ctx.here(*spot, 0, -0.05)
    screen = ctx.colour("metal") * 0.3
    ctx.s.box(x, y, h, min(w, ctx.u(0.9, 1.5)), 0.08, ctx.u(0.5, 0.8), spot[2], f.TV, screen, ctx.s.new_obj())
    return True


def along(ctx: Ctx, builder, w, d, h, *args, region=None, reserve=0.3, corner=False, **kw):
    """Put one wall-standing item (cabinet, shelf, fridge, machine) if there is room."""
    spot = wall_spot(ctx, w, d, h, region=region, reserve=reserve, corner=corner)
    if spot is not None:
        builder(ctx, *spot, *args, **kw)
    return spot


def counter_runs(ctx: Ctx, k, region=None, sink=0.5, upper=0.5, stove=0.5, lengths=(1.2, 3.5)):
    placed = []
    for i in range(k):
        for length in np.linspace(lengths[1], lengths[0], 4) * ctx.u(0.75, 1.0):
            spot = wall_spot(ctx, length, 0.62, 0.95, region=region, reserve=0.8)
            if spot is not None:
                f.counter_run(ctx, *spot, length, sink=sink if i == 0 else sink / 3, upper=upper,
                              stove=stove if i == 0 else stove / 2)
                placed.append(spot)
                break
    return placed


def shelves_along(ctx: Ctx, k, region=None, h=(1.6, 2.2), d=(0.3, 0.45), label=f.BOOKSHELF, w=(0.8, 2.0)):
    for _ in range(k):
        sw, sd, sh = ctx.u(*w), ctx.u(*d), min(ctx.u(*h), ctx.room.H - 0.1)
        along(ctx, f.bookshelf, sw, sd, sh, sw, sd, sh, label=label, region=region)


def cabinets_along(ctx: Ctx, k, region=None, h=(0.7, 2.0), w=(0.5, 1.4), d=(0.4, 0.6), label=f.CABINET):
    for _ in range(k):
        cw, cd, ch = ctx.u(*w), ctx.u(*d), ctx.u(*h)
        along(ctx, f.cabinet, cw, cd, ch, cw, cd, ch, region=region, label=label)


def hangings(ctx: Ctx, pictures=(0, 2)):
    for _ in range(ctx.n(*pictures)):
        f.on_wall(ctx, f.PICTURE, ctx.u(0.3, 1.2), ctx.u(0.3, 0.9), ctx.u(1.2, 1.6))


# --- parts shared by several types ---------------------------------------------------------
def bedroom_core(ctx: Ctx, region=None, beds=None):
    beds = beds if beds is not None else (2 if ctx.chance(0.15) else 1)
    for _ in range(beds):
        double = ctx.chance(0.6 if beds == 1 else 0.4)
        bw, bl = (ctx.u(1.35, 1.85), ctx.u(1.95, 2.15)) if double else (ctx.u(0.85, 1.05), ctx.u(1.9, 2.05))
        spot = wall_spot(ctx, bw, bl, 1.1, region=region, reserve=0.4)
        if spot is None:
            continue
        f.bed(ctx, *spot, bw, bl)
        for side in (-1, 1):
            if ctx.chance(0.6):
                x, y = ctx.here(*spot, side * (bw / 2 + 0.3), -bl / 2 + 0.25)
                if put(ctx, x, y, 0.45, 0.4, spot[2]):
                    f.cabinet(ctx, x, y, spot[2], 0.45, 0.4, ctx.u(0.45, 0.65), label=f.NIGHTSTAND)
                    f.clutter_on(ctx, x, y, spot[2], 0.3, 0.3, 0.55, 1)
    if ctx.chance(0.6):
        w, h = ctx.u(0.8, 2.0), ctx.u(1.7, 2.2)
        along(ctx, f.cabinet, w, 0.6, h, w, 0.6, h, region=region)
    if ctx.chance(0.45):
        w = ctx.u(0.8, 1.6)
        spot = along(ctx, f.cabinet, w, 0.5, 0.9, w, 0.5, ctx.u(0.7, 1.0), region=region, label=f.DRESSER)
        if spot is not None and ctx.chance(0.4):
            x, y = ctx.here(*spot, 0, -0.1)
            ctx.s.box(x, y, 0.95, 0.8, 0.08, 0.5, spot[2], f.TV, ctx.colour("metal") * 0.3, ctx.s.new_obj())
    if ctx.chance(0.3):
        desk_station(ctx, region, w=(0.9, 1.3), monitor=0.3)
    if ctx.chance(0.2):
        spot = ctx.room.free_spot(ctx.rng, 0.85, 0.85, region=region, margin=0.2)
        if spot is not None:
            f.chair(ctx, *spot[:2], ctx.u(-np.pi, np.pi), "arm")
    if ctx.chance(0.15):
        shelves_along(ctx, 1, region, h=(1.0, 2.0))
    f.floor_clutter(ctx, ctx.n(0, 4), labels=(f.CLOTHES, f.BAG, f.BOX, f.LAMP, f.OTHERPROP), region=region)


def living_core(ctx: Ctx, region=None, groups=1, free=None):
    for g in range(groups):
        seating(ctx, region, free=ctx.chance(0.3) if free is None else free)
    if ctx.chance(0.6):
        tv_unit(ctx, region)
    if ctx.chance(0.35):
        spot = ctx.room.free_spot(ctx.rng, 0.85, 0.85, region=region, margin=0.2)
        if spot is not None:
            f.chair(ctx, *spot[:2], ctx.u(-np.pi, np.pi), "arm")
    if ctx.chance(0.35):
        shelves_along(ctx, ctx.n(1, 2), region, h=(0.9, 2.1))
    if ctx.chance(0.35):
        cabinets_along(ctx, 1, region, h=(0.5, 1.2))
    if ctx.chance(0.08):
        piano = ctx.colour("wood")
        along(ctx, f.machine, 1.5, 0.6, 1.3, 1.5, 0.6, 1.25, colour=piano, region=region)
    if ctx.chance(0.3):
        spot = ctx.room.free_spot(ctx.rng, 2.0, 1.4, region=region)
        if spot is not None:
            f.rug(ctx, *spot, 2.0, 1.4)
    f.floor_clutter(ctx, ctx.n(0, 3), labels=(f.OTHERPROP, f.LAMP, f.OTHERPROP, f.BAG), region=region)


def kitchen_core(ctx: Ctx, region=None, runs=(1, 2)):
    counter_runs(ctx, ctx.n(*runs), region, sink=0.85, upper=0.6, stove=0.6)
    if ctx.chance(0.85):
        along(ctx, f.fridge, 0.9, 0.72, 2.0, region=region, reserve=0.6)
    if ctx.chance(0.2):
        along(ctx, f.cabinet, 0.6, 0.6, 2.1, 0.6, 0.6, 2.1, region=region)
    f.floor_clutter(ctx, ctx.n(0, 2), labels=(f.OTHERPROP,), size=(0.25, 0.4), region=region)


def bath_core(ctx: Ctx, region=None):
    # The tub or shower first: it needs a whole wall end, the rest fits around it.
    if ctx.chance(0.55):
        bw, bd = ctx.u(1.45, 1.75), ctx.u(0.7, 0.82)
        along(ctx, f.bathtub, bw, bd, 0.6, bw, bd, region=region, corner=True, reserve=0.2)
    elif ctx.chance(0.8):
        sw = ctx.u(0.8, 1.0)
        along(ctx, f.shower, sw, sw, 2.0, sw, region=region, corner=True, reserve=0.2)
    spot = wall_spot(ctx, 0.45, 0.7, 0.8, region=region, reserve=0.4, corner=ctx.chance(0.5))
    if spot is not None and ctx.chance(0.95):
        f.toilet(ctx, *spot)
    pedestal = ctx.chance(0.3)
    w = 0.6 if pedestal else ctx.u(0.6, 1.4)
    spot = wall_spot(ctx, w, 0.5, 0.95, region=region, reserve=0.5)
    if spot is None:  # no room for a vanity unit: a pedestal basin then
        pedestal, w = True, 0.6
        spot = wall_spot(ctx, w, 0.5, 0.95, region=region, reserve=0.4)
    if spot is not None:
        f.vanity(ctx, *spot, w, pedestal)


# --- the 21 recipes ------------------------------------------------------------------------
def apartment(rng, srng):
    ctx = start(rng, srng, "apartment", (5.5, 10.0), (4.5, 8.0), (2.4, 2.8), l_shape=0.5, doors=(2, 3), windows=(1, 3),
                curtains=0.5)
    room = ctx.room
    long_x = room.W >= room.D
    parts = ["bed", "living"]
    parts += (["kitchen"] if ctx.chance(0.75) else []) + (["dining"] if ctx.chance(0.3) else [])
    if ctx.chance(0.15):
        parts.append("bath")
    parts = [parts[i] for i in rng.permutation(len(parts))][:3]
    cuts = np.sort(rng.uniform(0.3, 0.7, len(parts) - 1)) if len(parts) > 2 else np.array([ctx.u(0.4, 0.6)])
    edges = np.concatenate([[0.0], cuts, [1.0]])
    for k, part in enumerate(parts):
        a, b = edges[k], edges[k + 1]
        region = (a * room.W, 0, b * room.W, room.D) if long_x else (0, a * room.D, room.W, b * room.D)
        if k > 0 and ctx.chance(0.5):  # an interior wall with a passage
            span = (0.0, ctx.u(0.45, 0.7)) if ctx.chance(0.5) else (ctx.u(0.3, 0.55), 1.0)
            f.partition(ctx, x=a * room.W, span=span) if long_x else f.partition(ctx, y=a * room.D, span=span)
        {"bed": bedroom_core, "living": living_core, "kitchen": lambda c, r: kitchen_core(c, r, (1, 1)),
         "dining": lambda c, r: table_set(c, region=r), "bath": bath_core}[part](ctx, region)
    hangings(ctx, (0, 3))
    return ctx


def bathroom(rng, srng):
    ctx = start(rng, srng, "bathroom", (1.5, 3.0), (1.8, 3.6), (2.3, 2.7), l_shape=0.1, windows=(0, 1), curtains=0.2)
    bath_core(ctx)
    if ctx.chance(0.25):
        cabinets_along(ctx, 1, h=(0.8, 2.0), w=(0.4, 0.8), d=(0.3, 0.45))
    if ctx.chance(0.15):
        shelves_along(ctx, 1, h=(1.0, 1.8), d=(0.25, 0.35), w=(0.4, 0.8), label=f.SHELVES)
    if ctx.chance(0.08):
        along(ctx, f.machine, 0.6, 0.6, 0.9, 0.6, 0.6, 0.88)  # washing machine
    for _ in range(ctx.n(0, 2)):
        f.on_wall(ctx, f.TOWEL, ctx.u(0.3, 0.6), ctx.u(0.4, 0.8), ctx.u(0.8, 1.2))
    f.floor_clutter(ctx, ctx.n(0, 2), labels=(f.OTHERPROP, f.BAG), size=(0.2, 0.35))
    return ctx


def bedroom(rng, srng):
    ctx = start(rng, srng, "bedroom", (2.8, 5.0), (3.0, 5.5), (2.4, 2.8), l_shape=0.15, doors=(1, 2), windows=(1, 2),
                curtains=0.6)
    bedroom_core(ctx)
    hangings(ctx, (0, 2))
    return ctx


def library(rng, srng):
    ctx = start(rng, srng, "library", (6.0, 12.0), (5.0, 10.0), (2.6, 3.5), l_shape=0.3, doors=(1, 3), windows=(1, 3))
    room = ctx.room
    store = ctx.chance(0.3)
    sh = (1.0, 1.5) if store else (1.5, 2.2)
    along_x = ctx.chance(0.5)
    span, other = (room.W, room.D) if along_x else (room.D, room.W)
    banks = 2 if span > 8.0 and ctx.chance(0.6) else 1  # blocks of rows with a main aisle between
    length = min(6.0, (span - 1.6 - (banks - 1) * 1.5) / banks * ctx.u(0.6, 1.0))
    pitch = ctx.u(1.3, 1.9)
    rows = max(2, int((other * ctx.u(0.55, 0.9) - 1.0) / pitch) + 1)
    total = banks * length + (banks - 1) * 1.5
    a0 = ctx.u(0.8, max(0.85, span - total - 0.8))
    o0 = ctx.u(0.9, 1.3) if ctx.chance(0.5) else other - 0.9 - (rows - 1) * pitch
    h = min(ctx.u(*sh), room.H - 0.1)
    yaw = 0.0 if along_x else HALF_PI
    for b in range(banks):
        c = a0 + length / 2 + b * (length + 1.5)
        for r in range(rows):
            x, y = (c, o0 + r * pitch) if along_x else (o0 + r * pitch, c)
            if length > 1.0 and put(ctx, x, y, length, 0.55, yaw):
                f.bookshelf(ctx, x, y, yaw, length, 0.55, h, double=True)
    shelves_along(ctx, ctx.n(1, 4), h=sh)
    for _ in range(ctx.n(1, 3)):
        table_set(ctx, w=(1.4, 2.6), d=(0.8, 1.2), round_=0.2, clutter=2)
    if ctx.chance(0.5):
        w = ctx.u(1.5, 3.0)
        along(ctx, f.counter_run, w, 0.7, 1.1, w, 0.7, reserve=1.0)
    if ctx.chance(0.25):
        seating(ctx, free=True, coffee=0.5)
    if store:
        for _ in range(ctx.n(1, 3)):
            spot = ctx.room.free_spot(ctx.rng, 1.2, 0.8, margin=0.5)
            if spot is not None:
                f.table(ctx, *spot, 1.2, 0.8, 0.8)
                f.clutter_on(ctx, *spot, 1.2, 0.8, 0.8, ctx.n(2, 5))
    return ctx


def classroom(rng, srng):
    ctx = start(rng, srng, "classroom", (6.0, 10.0), (5.5, 9.0), (2.7, 3.3), doors=(1, 2), windows=(1, 4), blinds=0.4)
    room = ctx.room
    front = int(rng.integers(4))  # the class faces this wall
    if ctx.chance(0.9):
        f.on_wall(ctx, f.WHITEBOARD, ctx.u(2.0, 4.0), ctx.u(1.0, 1.3), 0.9, colour=ctx.colour("ceramic"),
                  walls=[front])
    pair = ctx.chance(0.5)
    dw, dd = (ctx.u(1.1, 1.6), 0.5) if pair else (ctx.u(0.55, 0.7), 0.5)
    lab = f.TABLE if ctx.chance(0.5) else f.DESK
    wall = room.walls[front]
    depth = room.D if abs(wall.normal[1]) > 0.5 else room.W
    rows = int((depth - 2.2) / ctx.u(0.95, 1.2))
    cols = int((wall.length - 1.0) / (dw + ctx.u(0.35, 0.7)))
    yaw = wall.yaw + np.pi  # students face the front wall
    colour, chair_col = ctx.colour("wood"), ctx.colour("chair")
    for r in range(rows):
        for c in range(cols):
            off = 1.9 + r * (depth - 2.6) / max(rows, 1)
            x, y = wall.point(0.6 + (c + 0.5) * (wall.length - 1.2) / cols, off)
            if not put(ctx, x, y, dw, dd, yaw):
                continue
            if lab == f.DESK:
                f.desk(ctx, x, y, yaw, dw, dd, 0.72, colour=colour, monitor=0.0)
            else:
                f.table(ctx, x, y, yaw, dw, dd, 0.72, colour=colour)
            for k in range(2 if pair else 1):
                lx = (k - 0.5) * dw / 2 if pair else 0.0
                cx, cy = ctx.here(x, y, yaw, lx, -dd / 2 - 0.3)
                f.chair(ctx, cx, cy, yaw, "wood", chair_col)
    spot = wall_spot(ctx, 1.4, 0.7, 0.8, walls=[front], reserve=0.6)
    if spot is not None and ctx.chance(0.8):
        f.desk(ctx, *spot, 1.4, 0.7, monitor=0.5)
    if ctx.chance(0.4):
        cabinets_along(ctx, ctx.n(1, 3), h=(0.8, 1.9))
    if ctx.chance(0.2):
        shelves_along(ctx, 1)
    return ctx


def closet(rng, srng):
    ctx = start(rng, srng, "closet", (0.9, 2.4), (1.0, 2.8), (2.3, 2.7), windows=(0, 0))
    for _ in range(ctx.n(1, 3)):
        kind = rng.choice(3, p=(0.45, 0.3, 0.25))
        w = ctx.u(0.6, 1.8)
        if kind == 0:  # hanging clothes on a rail
            spot = wall_spot(ctx, w, 0.55, 0.5)
            if spot is not None:
                x, y = ctx.here(*spot, 0, 0)
                ctx.s.box(x, y, ctx.u(0.7, 1.1), w, 0.55, ctx.u(0.6, 0.9), spot[2], f.CLOTHES,
                          ctx.colour("any"), ctx.s.new_obj(), skip=("back",))
                if ctx.chance(0.7):
                    ctx.s.box(x, y, 1.75, w, 0.4, 0.02, spot[2], f.SHELVES, ctx.colour("wood"),
                              ctx.s.new_obj())
        elif kind == 1:
            h = min(ctx.u(1.5, 2.2), ctx.room.H - 0.1)
            along(ctx, f.bookshelf, w, 0.4, h, w, 0.4, h, label=f.SHELVES if ctx.chance(0.6) else f.BOOKSHELF,
                  books=0.4, reserve=0.0)
        else:
            h = ctx.u(0.8, 2.0)
            along(ctx, f.cabinet, w, 0.5, h, w, 0.5, h, reserve=0.0)
    f.floor_clutter(ctx, ctx.n(1, 4), labels=(f.BOX, f.BAG, f.OTHERPROP, f.CLOTHES), size=(0.2, 0.45))
    if ctx.chance(0.1):
        along(ctx, f.machine, 0.6, 0.6, 0.9, 0.6, 0.6, 0.88, reserve=0.0)
    return ctx


def computer_cluster(rng, srng):
    ctx = start(rng, srng, "computer_cluster", (5.0, 10.0), (4.5, 8.0), (2.5, 3.2), doors=(1, 2), windows=(0, 2), blinds=0.4)
    room = ctx.room
    station = ctx.u(0.8, 1.1)
    colour, chair_col = ctx.colour("wood"), ctx.colour("chair")
    if ctx.chance(0.4):  # desks along the walls
        for _ in range(ctx.n(2, 4)):
            n = ctx.n(2, 5)
            spot = wall_spot(ctx, n * station, 0.75, 0.8, reserve=0.8)
            if spot is None:
                continue
            f.desk(ctx, *spot, n * station, 0.75, colour=colour, monitor=0.0)
            _stations(ctx, *spot, n, station, 0.75, chair_col)
    along_x = room.W > room.D
    span, other = (room.W, room.D) if along_x else (room.D, room.W)
    n = max(2, int((span - 2.0) / station))
    pitch = ctx.u(1.7, 2.3)
    for r in range(int((other - 1.6) / pitch)):
        o = 1.3 + r * pitch
        c = span / 2
        x, y = (c, o) if along_x else (o, c)
        yaw = 0.0 if along_x else -HALF_PI
        if not put(ctx, x, y, n * station, 0.75, yaw):
            continue
        f.desk(ctx, x, y, yaw, n * station, 0.75, colour=colour, monitor=0.0)
        _stations(ctx, x, y, yaw, n, station, 0.75, chair_col)
    if ctx.chance(0.4):
        along(ctx, f.machine, 0.6, 0.6, 1.1, 0.6, 0.6, 1.0)
    if ctx.chance(0.4):
        f.on_wall(ctx, f.WHITEBOARD, ctx.u(1.5, 3.0), 1.1, 0.9, colour=ctx.colour("ceramic"))
    return ctx


def _stations(ctx: Ctx, cx, cy, yaw, n, station, d, chair_col):
    for k in range(n):
        lx = (k - (n - 1) / 2) * station
        mx, my = ctx.here(cx, cy, yaw, lx, -d / 2 + 0.2)
        ctx.s.box(mx, my, 0.85, ctx.u(0.45, 0.6), 0.05, 0.35, yaw, f.OTHERPROP, ctx.colour("metal") * 0.4,
                  ctx.s.new_obj())
        ctx.s.box(mx, my, 0.75, 0.1, 0.1, 0.1, yaw, f.OTHERPROP, ctx.colour("metal") * 0.4, ctx.s.new_obj())
        if ctx.chance(0.5):
            px, py = ctx.here(cx, cy, yaw, lx + station * 0.3, -d / 2 + 0.25)
            ctx.s.box(px, py, 0.0, 0.2, 0.45, 0.45, yaw, f.OTHERPROP, ctx.colour("metal") * 0.4,
                      ctx.s.new_obj())
        x, y = ctx.here(cx, cy, yaw, lx, d / 2 + 0.35)
        f.chair(ctx, x, y, yaw + np.pi, "office", chair_col)


def conference_room(rng, srng):
    ctx = start(rng, srng, "conference_room", (4.0, 9.0), (3.5, 7.0), (2.5, 3.2), doors=(1, 2), windows=(0, 3), curtains=0.2,
                blinds=0.3)
    room = ctx.room
    long_ = max(room.W, room.D)
    short = min(room.W, room.D)
    tw = ctx.u(0.45, 0.72) * long_
    td = min(ctx.u(1.0, 1.7), short - 2.0)
    yaw = 0.0 if room.W >= room.D else HALF_PI
    cx, cy = room.W / 2 + ctx.u(-0.3, 0.3), room.D / 2 + ctx.u(-0.3, 0.3)
    if td > 0.7 and put(ctx, cx, cy, tw + 1.0, td + 1.0, yaw):
        f.table(ctx, cx, cy, yaw, tw, td, 0.74, colour=ctx.colour("wood"))
        chairs_around(ctx, cx, cy, yaw, tw, td, spacing=ctx.u(0.65, 0.85), ends=ctx.chance(0.6),
                      style="office" if ctx.chance(0.75) else None)
        f.clutter_on(ctx, cx, cy, yaw, tw, td, 0.74, ctx.n(1, 5))
    else:
        table_set(ctx, w=(1.6, 2.6), d=(0.9, 1.2), round_=0.0, clutter=2)
    if ctx.chance(0.8):
        label = f.WHITEBOARD if ctx.chance(0.5) else f.TV
        f.on_wall(ctx, label, ctx.u(1.2, 2.5), ctx.u(0.7, 1.2), 1.0,
                  colour=ctx.colour("ceramic") if label == f.WHITEBOARD else ctx.colour("metal") * 0.3)
    if ctx.chance(0.4):
        cabinets_along(ctx, 1, h=(0.7, 1.0), w=(1.2, 2.0))
    if ctx.chance(0.3):
        for _ in range(ctx.n(2, 5)):
            spot = wall_spot(ctx, 0.55, 0.55, 1.0, reserve=0.1)
            if spot is not None:
                f.chair(ctx, *spot)
    return ctx


def copy_room(rng, srng):
    ctx = start(rng, srng, "copy_room", (2.0, 4.5), (2.0, 4.5), (2.4, 2.9), doors=(1, 2), windows=(0, 1))
    for _ in range(ctx.n(1, 2) if ctx.chance(0.9) else 0):
        w, d, h = ctx.u(0.55, 1.0), ctx.u(0.55, 0.75), ctx.u(0.9, 1.25)
        along(ctx, f.machine, w, d, h, w, d, h, reserve=0.7)
    if ctx.chance(0.7):
        counter_runs(ctx, 1, sink=0.1, upper=0.5, stove=0.0, lengths=(1.0, 3.0))
    if ctx.chance(0.5):
        w = ctx.u(0.9, 2.0)
        along(ctx, f.cabinet, w, 0.4, 1.9, w, 0.4, ctx.u(1.2, 1.9))  # mail boxes
    if ctx.chance(0.4):
        shelves_along(ctx, 1, h=(1.2, 2.0), label=f.SHELVES if ctx.chance(0.6) else f.BOOKSHELF)
    if ctx.chance(0.35):
        spot = ctx.room.free_spot(ctx.rng, 1.2, 0.7, margin=0.4)
        if spot is not None:
            f.table(ctx, *spot, 1.2, 0.7, 0.8)
            f.clutter_on(ctx, *spot, 1.2, 0.7, 0.8, ctx.n(1, 4))
    f.floor_clutter(ctx, ctx.n(1, 5), labels=(f.BOX, f.BOX, f.OTHERPROP, f.PAPER), size=(0.25, 0.5))
    return ctx


def dining_room(rng, srng):
    ctx = start(rng, srng, "dining_room", (3.0, 6.0), (3.0, 6.0), (2.4, 3.0), doors=(1, 2), windows=(1, 2), curtains=0.5)
    table_set(ctx, w=(1.3, 2.4), d=(0.8, 1.1), round_=0.3, spacing=ctx.u(0.6, 0.75))
    if ctx.chance(0.6):
        cabinets_along(ctx, 1, h=(0.8, 1.0), w=(1.2, 2.0), d=(0.4, 0.5))
    if ctx.chance(0.3):
        cabinets_along(ctx, 1, h=(1.8, 2.1), w=(0.8, 1.4), d=(0.4, 0.5))
    if ctx.chance(0.2):
        counter_runs(ctx, 1, sink=0.3, upper=0.3, lengths=(1.0, 2.5))
    if ctx.chance(0.15):
        table_set(ctx, w=(1.0, 1.6), d=(0.7, 0.9), round_=0.5)
    hangings(ctx, (0, 2))
    f.floor_clutter(ctx, ctx.n(0, 2), labels=(f.OTHERPROP, f.LAMP))
    return ctx


def game_room(rng, srng):
    ctx = start(rng, srng, "game_room", (4.0, 8.0), (4.0, 7.0), (2.5, 3.0), doors=(1, 2), windows=(0, 2))
    for _ in range(ctx.n(1, 2)):
        kind = rng.choice(3, p=(0.45, 0.35, 0.2))
        w, d, h = [(2.5, 1.35, 0.8), (2.74, 1.52, 0.76), (1.4, 0.75, 0.9)][kind]
        spot = ctx.room.free_spot(ctx.rng, w, d, margin=0.8, yaws=(0.0, HALF_PI))
        if spot is None:
            continue
        if kind == 2:
            f.machine(ctx, *spot, w, d, h, colour=ctx.colour("any"))
        else:
            f.table(ctx, *spot, w, d, h, colour=ctx.colour("any") if kind == 1 else ctx.colour("green"))
            if kind == 0:
                ctx.s.box(*spot[:2], 0.0, w - 0.3, d - 0.3, h - 0.1, spot[2], f.TABLE, ctx.colour("wood"),
                          ctx.s.new_obj(), solid=True)
    for _ in range(ctx.n(0, 3)):
        along(ctx, f.machine, 0.75, 0.8, 1.9, 0.75, 0.8, ctx.u(1.6, 1.9), colour=ctx.colour("any"),
              reserve=0.6)
    if ctx.chance(0.5):
        seating(ctx, coffee=0.4, arm=0.3)
    if ctx.chance(0.5):
        tv_unit(ctx)
    if ctx.chance(0.2):
        w = ctx.u(1.5, 2.5)
        along(ctx, f.counter_run, w, 0.62, 1.0, w, reserve=0.8)
    for _ in range(ctx.n(0, 3)):
        spot = ctx.room.free_spot(ctx.rng, 0.5, 0.5)
        if spot is not None:
            f.chair(ctx, *spot[:2], ctx.u(-np.pi, np.pi))
    return ctx


def gym(rng, srng):
    ctx = start(rng, srng, "gym", (5.0, 12.0), (5.0, 10.0), (2.6, 3.5), doors=(1, 2), windows=(0, 3))
    for _ in range(ctx.n(1, 5)):
        spot = wall_spot(ctx, 0.9, 2.0, 1.4, reserve=0.4) if ctx.chance(0.6) else \
            ctx.room.free_spot(ctx.rng, 0.9, 2.0, margin=0.3)
        if spot is not None:
            f.treadmill(ctx, *spot)
    for _ in range(ctx.n(1, 3)):
        spot = ctx.room.free_spot(ctx.rng, 1.7, 1.3, margin=0.3)
        if spot is not None:
            f.weight_bench(ctx, *spot)
    for _ in range(ctx.n(0, 3)):
        spot = ctx.room.free_spot(ctx.rng, 1.0, 2.0, margin=0.1)
        if spot is not None:
            ctx.s.box(*spot[:2], 0.0, 1.0, 2.0, 0.03, spot[2], f.OTHERPROP, ctx.colour("fabric"),
                      ctx.s.new_obj())
    for _ in range(ctx.n(0, 2)):
        w = ctx.u(1.0, 2.0)
        along(ctx, f.bookshelf, w, 0.5, 1.2, w, 0.5, ctx.u(0.8, 1.3), label=f.OTHERFURN, books=0.0)
    if ctx.chance(0.7):
        f.on_wall(ctx, f.MIRROR, ctx.u(2.0, 5.0), ctx.u(1.5, 1.9), 0.3, colour=ctx.colour("glass"))
    f.floor_clutter(ctx, ctx.n(0, 4), labels=(f.OTHERPROP,), size=(0.2, 0.5))
    if ctx.chance(0.3):
        for _ in range(ctx.n(1, 3)):
            along(ctx, f.machine, 1.2, 0.4, 0.45, 1.2, 0.4, 0.45, reserve=0.2)  # benches
    return ctx


def hallway(rng, srng):
    w = float(rng.uniform(1.3, 2.4))
    if rng.random() < 0.35:  # an L-shaped corridor
        a, b = float(rng.uniform(max(4.0, w + 2.5), 11.0)), float(rng.uniform(w + 2.0, 8.0))
        right, top = rng.random() < 0.5, rng.random() < 0.5
        nx, ny = b - w, a - w
        x0, y0 = (b - nx if right else 0.0), (a - ny if top else 0.0)
        ctx = start(rng, srng, "hallway", (b, b), (a, a), (2.4, 3.0), notch=(x0, y0, x0 + nx, y0 + ny), doors=(2, 6),
                    windows=(0, 1))
    else:
        ctx = start(rng, srng, "hallway", (w, w), (4.0, 13.0), (2.4, 3.0), doors=(2, 6), windows=(0, 1))
    if ctx.chance(0.3):
        for _ in range(ctx.n(1, 3)):
            spot = wall_spot(ctx, 0.5, 0.5, 1.0, reserve=0.2)
            if spot is not None:
                f.chair(ctx, *spot)
    if ctx.chance(0.3):
        cabinets_along(ctx, ctx.n(1, 3), h=(0.8, 1.9), d=(0.35, 0.5))
    if ctx.chance(0.2):
        along(ctx, f.machine, 1.0, 0.12, 0.6, 1.0, 0.12, 0.5, z0=0.1, colour=ctx.colour("ceramic"),
              reserve=0.0)
    if ctx.chance(0.15):
        along(ctx, f.bookshelf, 1.0, 0.35, 1.5, 1.0, 0.35, 1.4)
    if ctx.chance(0.1):
        along(ctx, f.table, 1.0, 0.45, 0.8, 1.0, 0.45, 0.8, reserve=0.0)
    hangings(ctx, (0, 3))
    f.floor_clutter(ctx, ctx.n(0, 2), labels=(f.OTHERPROP,), size=(0.25, 0.4))
    return ctx


def kitchen(rng, srng):
    ctx = start(rng, srng, "kitchen", (2.4, 5.0), (2.4, 5.5), (2.4, 2.8), l_shape=0.15, doors=(1, 2), windows=(0, 2))
    kitchen_core(ctx, runs=(1, 3))
    if ctx.chance(0.25):
        w = ctx.u(1.2, 2.0)
        spot = ctx.room.free_spot(ctx.rng, w, 0.9, margin=0.8, yaws=(0.0, HALF_PI))
        if spot is not None:
            f.cabinet(ctx, *spot, w, 0.85, 0.88)
            ctx.s.box(*spot[:2], 0.88, w + 0.05, 0.9, 0.04, spot[2], f.COUNTER, ctx.colour("counter"),
                      ctx.s.new_obj())
    if ctx.chance(0.35):
        table_set(ctx, w=(0.9, 1.5), d=(0.7, 0.9), round_=0.4, spacing=0.75)
    return ctx


def laundry_room(rng, srng):
    public = rng.random() < 0.2
    size = ((4.0, 7.0), (3.5, 6.0)) if public else ((1.8, 4.5), (2.0, 4.5))
    ctx = start(rng, srng, "laundry_room", *size, (2.3, 2.8), doors=(1, 1), windows=(0, 1))
    for _ in range(ctx.n(2, 3) if public else 1):
        n = ctx.n(3, 6) if public else ctx.n(1, 3)
        w = 0.65 * n
        spot = wall_spot(ctx, w, 0.7, 0.95, reserve=0.7)
        if spot is None:
            continue
        colour = ctx.colour("metal")
        stacked = ctx.chance(0.3)
        for k in range(n):
            x, y = ctx.here(*spot, (k - (n - 1) / 2) * 0.65, 0)
            f.machine(ctx, x, y, spot[2], 0.62, 0.65, 0.88, colour=colour)
            if stacked:
                f.machine(ctx, x, y, spot[2], 0.62, 0.65, 0.85, colour=colour, z0=0.96)
        if not stacked and ctx.chance(0.4):
            x, y = ctx.here(*spot, 0, -0.05)
            ctx.s.box(x, y, 0.98, w, 0.6, 0.04, spot[2], f.COUNTER, ctx.colour("counter"), ctx.s.new_obj())
    if ctx.chance(0.5):
        w = ctx.u(0.6, 1.2)
        spot = wall_spot(ctx, w, 0.55, 0.95, reserve=0.5)
        if spot is not None:
            f.cabinet(ctx, *spot, w, 0.55, 0.8)
            x, y = ctx.here(*spot, 0, 0.02)
            ctx.s.box(x, y, 0.8, 0.5, 0.45, 0.2, spot[2], f.SINK, ctx.colour("ceramic"), ctx.s.new_obj())
    if ctx.chance(0.45):
        shelves_along(ctx, 1, h=(1.2, 2.0), label=f.SHELVES if ctx.chance(0.7) else f.BOOKSHELF)
    if ctx.chance(0.3):
        cabinets_along(ctx, 1, h=(0.8, 2.0))
    if ctx.chance(0.25):
        spot = ctx.room.free_spot(ctx.rng, 1.2, 0.7, margin=0.4)
        if spot is not None:
            f.table(ctx, *spot, 1.2, 0.7, 0.85)
    f.floor_clutter(ctx, ctx.n(1, 4), labels=(f.OTHERPROP, f.CLOTHES, f.BAG, f.OTHERPROP), size=(0.3, 0.55))
    return ctx


def living_room(rng, srng):
    lounge = rng.random() < 0.25
    size = ((6.0, 10.0), (5.0, 8.0)) if lounge else ((3.5, 7.0), (3.5, 6.5))
    ctx = start(rng, srng, "living_room", *size, (2.4, 3.0), l_shape=0.2, doors=(1, 2), windows=(1, 3), curtains=0.6)
    living_core(ctx, groups=ctx.n(2, 3) if lounge else 1, free=None)
    if ctx.chance(0.2):
        table_set(ctx, w=(1.2, 1.8), d=(0.8, 1.0))
    if ctx.chance(0.12):
        desk_station(ctx)
    hangings(ctx, (0, 3))
    return ctx


def lobby(rng, srng):
    ctx = start(rng, srng, "lobby", (6.0, 14.0), (5.0, 11.0), (2.7, 4.0), l_shape=0.4, doors=(2, 5),
                windows=(1, 4))
    if ctx.chance(0.5):
        f.door(ctx, width=ctx.u(1.5, 2.0))
    for _ in range(ctx.n(1, 3)):
        seating(ctx, free=ctx.chance(0.6), coffee=0.6, arm=0.6)
    if ctx.chance(0.5):
        w = ctx.u(2.0, 4.0)
        spot = ctx.room.free_spot(ctx.rng, w, 0.7, margin=0.8, yaws=(0.0, HALF_PI, np.pi, -HALF_PI))
        if spot is not None:
            f.cabinet(ctx, *spot, w, 0.65, 1.05, label=f.COUNTER if ctx.chance(0.6) else f.DESK)
            x, y = ctx.here(*spot, 0, -0.9)
            f.chair(ctx, x, y, spot[2], "office")
    for _ in range(ctx.n(0, 4)):
        spot = ctx.room.free_spot(ctx.rng, 0.7, 0.7, margin=0.4)
        if spot is not None:
            f.table(ctx, *spot, 0.7, 0.7, 0.72, round_=ctx.chance(0.5))
            for k in range(ctx.n(0, 3)):
                a = spot[2] + k * 2 * HALF_PI / 1.5
                x, y = ctx.here(*spot[:2], a, 0, 0.65)
                f.chair(ctx, x, y, a + np.pi)
    for _ in range(ctx.n(0, 2)):
        along(ctx, f.machine, 1.5, 0.45, 0.45, 1.5, 0.45, 0.45, colour=ctx.colour("wood"), reserve=0.4)
    if ctx.chance(0.3):
        along(ctx, f.machine, 0.9, 0.8, 1.9, 0.9, 0.8, 1.8, colour=ctx.colour("any"))  # vending machine
    f.floor_clutter(ctx, ctx.n(1, 4), labels=(f.OTHERPROP,), size=(0.3, 0.6))
    hangings(ctx, (0, 3))
    return ctx


def office(rng, srng):
    open_plan = rng.random() < 0.2
    size = ((5.5, 10.0), (5.0, 8.0)) if open_plan else ((2.5, 5.5), (2.5, 5.5))
    ctx = start(rng, srng, "office", *size, (2.4, 3.0), l_shape=0.1, doors=(1, 2), windows=(0, 2), blinds=0.4)
    if open_plan:
        for _ in range(ctx.n(2, 4)):
            dw, dd = ctx.u(1.2, 1.6), ctx.u(0.7, 0.8)
            spot = ctx.room.free_spot(ctx.rng, 2 * dw, 2 * dd + 1.4, margin=0.2, yaws=(0.0, HALF_PI))
            if spot is None:
                continue
            for side in (-1, 1):
                for k in (-1, 1):
                    x, y = ctx.here(*spot, k * dw / 2, side * dd / 2)
                    yaw = spot[2] + (0.0 if side > 0 else np.pi)
                    f.desk(ctx, x, y, yaw, dw, dd)
                    cx, cy = ctx.here(x, y, yaw, 0, dd / 2 + 0.35)
                    f.chair(ctx, cx, cy, yaw + np.pi, "office")
        for _ in range(ctx.n(1, 4)):
            desk_station(ctx)
    else:
        for _ in range(ctx.n(1, 3)):
            desk_station(ctx, monitor=0.75)
    if ctx.chance(0.5):
        shelves_along(ctx, ctx.n(1, 2), h=(1.0, 2.1))
    if ctx.chance(0.6):
        cabinets_along(ctx, ctx.n(1, 3), h=(0.6, 1.4), w=(0.45, 1.0), d=(0.45, 0.65))
    if ctx.chance(0.3):
        table_set(ctx, w=(0.8, 1.4), d=(0.7, 0.9), round_=0.4, spacing=0.8)
    if ctx.chance(0.35):
        spot = wall_spot(ctx, 0.55, 0.55, 1.0, reserve=0.1)
        if spot is not None:
            f.chair(ctx, *spot)
    if ctx.chance(0.1):
        seating(ctx, coffee=0.3, arm=0.2, wide=(1.4, 2.0))
    if ctx.chance(0.3):
        f.on_wall(ctx, f.WHITEBOARD, ctx.u(1.0, 2.0), ctx.u(0.8, 1.2), 0.9, colour=ctx.colour("ceramic"))
    if ctx.chance(0.1):
        along(ctx, f.fridge, 0.5, 0.5, 0.9, mini=True)
    if ctx.chance(0.2):
        along(ctx, f.machine, 0.6, 0.5, 1.0, 0.6, 0.5, 0.9)
    hangings(ctx, (0, 2))
    f.floor_clutter(ctx, ctx.n(0, 3), labels=(f.OTHERPROP, f.BOX, f.BAG))
    return ctx


def stairs(rng, srng):
    ctx = start(rng, srng, "stairs", (2.2, 3.4), (3.5, 6.5), (3.5, 6.0), doors=(1, 2), windows=(0, 1))
    room = ctx.room
    long_y = room.D >= room.W
    span, other = (room.D, room.W) if long_y else (room.W, room.D)
    rise, tread = ctx.u(0.15, 0.19), ctx.u(0.25, 0.3)
    width = min(ctx.u(0.9, 1.4), other / 2 - 0.1)
    u_turn = ctx.chance(0.6) and other >= 2.2
    run = min(span - 1.4, (room.H / (2 if u_turn else 1) - 0.1) / rise * tread)
    n = max(3, int(run / tread))
    col, metal = ctx.colour("floor"), ctx.colour("metal")
    obj = ctx.s.new_obj()

    def xy(s_, t_):  # (along the flight, across it) -> world xy
        return (t_, s_) if long_y else (s_, t_)

    landing = 0.1 + n * tread
    flights = [(0.1, 1, (other - width) / 2 if not u_turn else 0.05)]
    if u_turn:
        flights.append((landing, -1, other - width - 0.05))
    for k, (s0, direction, lat0) in enumerate(flights):
        z_base = k * n * rise
        for i in range(n):
            a = s0 + direction * i * tread
            z = z_base + (i + 1) * rise
            lo = min(a, a + direction * tread)
            across = np.array([*xy(0, width), 0])
            ctx.s.quad(np.array([*xy(lo, lat0), z]), across, np.array([*xy(tread, 0), 0]), f.OTHERSTRUCT, col,
                       obj)
            ctx.s.quad(np.array([*xy(a, lat0), z - rise]), across, np.array([0, 0, rise]), f.OTHERSTRUCT,
                       col * 0.9, obj)
            if i % 4 == 0:  # railing posts
                for t in (lat0, lat0 + width):
                    ctx.s.tube(*xy(a, t), z, z + 0.9, 0.02, f.OTHERSTRUCT, metal, obj)
        a, b = sorted((s0, s0 + direction * n * tread))
        room.occupy(footprint(*xy((a + b) / 2, lat0 + width / 2), *xy(b - a, width), 0.0))
    if u_turn:
        z = n * rise
        cx, cy = xy(landing + 0.45, other / 2)
        label = f.FLOOR_ID if ctx.chance(0.5) else f.OTHERSTRUCT
        ctx.s.box(cx, cy, z - 0.1, *xy(0.9, other - 0.1), 0.1, 0.0, label, col, obj)
        room.occupy(footprint(cx, cy, *xy(0.9, other - 0.1), 0.0))
    if ctx.chance(0.2):
        cabinets_along(ctx, 1, h=(0.8, 1.5))
    f.floor_clutter(ctx, ctx.n(0, 2), labels=(f.OTHERPROP,))
    return ctx


def storage(rng, srng):
    garage = rng.random() < 0.2
    size = ((5.0, 8.0), (5.0, 8.0)) if garage else ((3.0, 9.0), (3.0, 8.0))
    ctx = start(rng, srng, "storage", *size, (2.2, 3.2), l_shape=0.3, doors=(1, 2), windows=(0, 1))
    if garage:
        f.door(ctx, width=ctx.u(2.4, 3.0))
        spot = ctx.room.free_spot(ctx.rng, 1.8, 4.5, margin=0.3)
        if spot is not None:
            f.machine(ctx, *spot, 1.8, 4.5, 1.3, label=f.OTHERPROP, colour=ctx.colour("any"))
    label = f.SHELVES if ctx.chance(0.6) else f.BOOKSHELF
    for _ in range(ctx.n(1, 5)):
        w, h = ctx.u(0.9, 2.5), ctx.u(1.5, 2.2)
        along(ctx, f.bookshelf, w, 0.5, h, w, 0.5, min(h, ctx.room.H - 0.1), label=label, books=0.0)
    for _ in range(ctx.n(2, 10)):  # stacks of boxes
        w, d = ctx.u(0.3, 0.7), ctx.u(0.3, 0.6)
        spot = wall_spot(ctx, w, d, 2.0, reserve=0.0) if ctx.chance(0.6) else \
            ctx.room.free_spot(ctx.rng, w, d, margin=0.05)
        if spot is None:
            continue
        z = 0.0
        for _k in range(ctx.n(1, 4)):
            h = ctx.u(0.25, 0.6)
            with ctx.movable(0.85):
                ctx.s.box(*spot[:2], z, w, d, h, spot[2] + ctx.u(-0.1, 0.1), f.BOX, ctx.colour("beige", 0.08),
                          ctx.s.new_obj())
            z += h
    if ctx.chance(0.5):
        cabinets_along(ctx, ctx.n(1, 3))
    for _ in range(ctx.n(0, 3)):
        w, d, h = ctx.u(0.5, 1.5), ctx.u(0.4, 0.9), ctx.u(0.6, 1.6)
        along(ctx, f.machine, w, d, h, w, d, h, colour=ctx.colour("any"), reserve=0.2)
    if ctx.chance(0.3):
        along(ctx, f.table, 1.8, 0.7, 0.9, 1.8, 0.7, 0.9)  # work bench
    if ctx.chance(0.15):
        along(ctx, f.fridge, 0.9, 0.72, 2.0)
    if ctx.chance(0.3):
        for _ in range(ctx.n(1, 3)):
            spot = ctx.room.free_spot(ctx.rng, 0.4, 0.4, margin=0.5)
            if spot is not None:
                f.column(ctx, spot[0], spot[1], ctx.u(0.12, 0.25))
    if ctx.chance(0.2):
        for _ in range(ctx.n(1, 4)):
            spot = ctx.room.free_spot(ctx.rng, 0.5, 0.5)
            if spot is not None:
                f.chair(ctx, *spot[:2], ctx.u(-np.pi, np.pi))
    if ctx.chance(0.1):
        seating(ctx, coffee=0.0, arm=0.0)
    f.floor_clutter(ctx, ctx.n(2, 6), labels=(f.OTHERPROP, f.BOX, f.BAG, f.OTHERPROP), size=(0.2, 0.7))
    return ctx


def misc(rng, srng):
    """Undefined or mixed spaces, and failed reconstructions of any type."""
    if rng.random() < 0.4:
        other = int(rng.integers(1, 21))
        ctx = RECIPES[other](rng, srng)
        ctx.fragment = True
        return ctx
    ctx = start(rng, srng, "misc", (1.8, 9.0), (1.8, 8.0), (2.3, 3.4), l_shape=0.3, doors=(1, 3), windows=(0, 2))
    blocks = [
        lambda: desk_station(ctx), lambda: table_set(ctx), lambda: seating(ctx),
        lambda: cabinets_along(ctx, 1), lambda: shelves_along(ctx, 1), lambda: counter_runs(ctx, 1),
        lambda: along(ctx, f.fridge, 0.9, 0.72, 2.0),
        lambda: along(ctx, f.machine, 0.8, 0.7, 1.2, 0.8, 0.7, ctx.u(0.6, 1.8), colour=ctx.colour("any")),
        lambda: f.floor_clutter(ctx, ctx.n(2, 6)), lambda: tv_unit(ctx),
        lambda: bedroom_core(ctx) if ctx.chance(0.3) else None,
        lambda: bath_core(ctx) if ctx.chance(0.2) else None,
    ]
    for k in rng.choice(len(blocks), size=ctx.n(2, 6), replace=True):
        blocks[k]()
    ctx.fragment = bool(rng.random() < 0.3)
    return ctx


RECIPES = {
    1: apartment, 2: bathroom, 3: bedroom, 4: library, 5: classroom, 6: closet, 7: computer_cluster,
    8: conference_room, 9: copy_room, 10: dining_room, 11: game_room, 12: gym, 13: hallway, 14: kitchen,
    15: laundry_room, 16: living_room, 17: lobby, 18: office, 19: stairs, 20: storage, 21: misc,
}


def build(scene_type: int, rng: np.random.Generator, srng: np.random.Generator) -> Ctx:
    return RECIPES[scene_type](rng, srng)
