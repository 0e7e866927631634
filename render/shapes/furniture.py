"""Furniture generators: table, cabinet (metres; up +y, front +z)."""

from __future__ import annotations

import numpy as np

from render.shapes.primitives import (
    Assembly,
    bevelled_box,
    box,
    capsule,
    cone,
    cylinder,
    pick_colour,
    sphere,
)


def _table_top(a: Assembly, rng: np.random.Generator, shape: str, w: float, d: float, h: float,
               t: float, colour: tuple) -> None:
    if shape == "rect":
        a.add(bevelled_box((w, t, d), rng.uniform(0.002, t / 2), (0, h - t / 2, 0)), colour)
    else:  # round or oval: a scaled disc
        disc = cylinder((0, h - t, 0), (0, h, 0), 0.5, 48)
        a.add(disc.scale((w, 1.0, d)), colour)


def table(rng: np.random.Generator) -> Assembly:
    """Top (rect / round / oval) on four legs, a pedestal, trestles or a desk's drawer block."""
    a = Assembly()
    wood = pick_colour(rng, "wood")
    top_colour = wood if rng.random() < 0.7 else pick_colour(rng, "paint")
    frame = wood if rng.random() < 0.6 else pick_colour(rng, "metal")
    kind = rng.choice(["dining", "dining", "coffee", "side", "desk"])
    shape = "rect" if kind == "desk" else rng.choice(["rect", "rect", "round", "oval"])
    if kind == "dining":
        w, d, h = rng.uniform(1.0, 2.0), rng.uniform(0.7, 1.0), rng.uniform(0.7, 0.78)
    elif kind == "coffee":
        w, d, h = rng.uniform(0.8, 1.3), rng.uniform(0.45, 0.7), rng.uniform(0.35, 0.48)
    elif kind == "side":
        w = d = rng.uniform(0.4, 0.6)
        h = rng.uniform(0.45, 0.65)
    else:
        w, d, h = rng.uniform(1.1, 1.6), rng.uniform(0.55, 0.75), rng.uniform(0.72, 0.76)
    if shape == "round":
        d = w = min(w, rng.uniform(0.6, 1.3))
    t = rng.uniform(0.025, 0.06)
    _table_top(a, rng, shape, w, d, h, t, top_colour)
    under = h - t
    base = rng.choice(["legs", "legs", "pedestal", "trestle"]) if kind != "desk" else "desk"
    if shape != "rect" and base == "trestle":
        base = "pedestal"
    lt = rng.uniform(0.03, 0.07)
    inset = rng.uniform(0.03, 0.1) + lt / 2
    if shape == "rect":
        corners = [(sx * (w / 2 - inset), sz * (d / 2 - inset)) for sx in (-1, 1) for sz in (-1, 1)]
    else:  # legs on the inscribed ellipse
        corners = [(np.cos(q) * (w / 2 - inset) * 0.75, np.sin(q) * (d / 2 - inset) * 0.75)
                   for q in np.radians([45, 135, 225, 315])]
    if base == "legs":
        leg = rng.choice(["square", "round", "tapered"])
        for x, z in corners:
            if leg == "square":
                a.add(box((lt, under + 0.01, lt), (x, (under + 0.01) / 2, z)), frame)
            elif leg == "round":
                a.add(cylinder((x, 0, z), (x, under + 0.01, z), lt / 2, 14), frame)
            else:
                a.add(cone((x, 0, z), (x, under + 0.01, z), lt * 0.25, lt * 0.55, 14), frame)
        if shape == "rect" and rng.random() < 0.6:  # apron
            ah = rng.uniform(0.05, 0.1)
            y = under - ah / 2 + 0.005
            a.add(box((w - 2 * inset, ah, lt * 0.5), (0, y, d / 2 - inset)), frame)
            a.add(box((w - 2 * inset, ah, lt * 0.5), (0, y, -d / 2 + inset)), frame)
            a.add(box((lt * 0.5, ah, d - 2 * inset), (w / 2 - inset, y, 0)), frame)
            a.add(box((lt * 0.5, ah, d - 2 * inset), (-w / 2 + inset, y, 0)), frame)
        if rng.random() < 0.3:  # lower shelf
            ys = rng.uniform(0.08, 0.2)
            xs, zs = max(abs(corners[0][0]), 0.05), max(abs(corners[0][1]), 0.05)
            a.add(box((2 * xs + lt * 0.8, 0.02, 2 * zs + lt * 0.8), (0, ys, 0)), top_colour)
    elif base == "pedestal":
        r = rng.uniform(0.04, 0.08)
        a.add(cylinder((0, 0.02, 0), (0, under + 0.01, 0), r, 20), frame)
        if rng.random() < 0.5:
            foot = min(w, d) * rng.uniform(0.25, 0.4)
            a.add(cone((0, 0, 0), (0, 0.05, 0), foot, foot * 0.7, 32), frame)
        else:
            n = int(rng.integers(3, 5))
            reach = min(w, d) * rng.uniform(0.3, 0.45)
            for k in range(n):
                q = 2 * np.pi * k / n + np.pi / 4
                a.add(capsule((0, 0.03, 0), (reach * np.cos(q), 0.025, reach * np.sin(q)), 0.025, 10), frame)
    elif base == "trestle":
        pt = rng.uniform(0.04, 0.08)
        for sx in (-1, 1):
            x = sx * (w / 2 - inset - 0.05)
            a.add(box((pt, under + 0.01, 0.08), (x, (under + 0.01) / 2, 0)), frame)
            a.add(box((pt * 1.2, 0.05, d * 0.8), (x, 0.025, 0)), frame)
            a.add(box((pt * 1.2, 0.04, d * 0.75), (x, under - 0.02, 0)), frame)
        a.add(box((w - 2 * inset - 0.1, 0.06, 0.04), (0, rng.uniform(0.15, 0.35), 0)), frame)
    else:  # desk: drawer block on one side, a panel or two legs on the other
        bw = rng.uniform(0.35, 0.5)
        sx = rng.choice([-1, 1])
        xb = sx * (w / 2 - bw / 2 - 0.01)
        a.add(box((bw, under + 0.01, d - 0.04), (xb, (under + 0.01) / 2, 0)), frame)
        n = int(rng.integers(2, 5))
        fh = (under - 0.04) / n
        handle = pick_colour(rng, "metal")
        for k in range(n):
            y = 0.03 + fh * (k + 0.5)
            a.add(box((bw - 0.03, fh - 0.012, 0.015), (xb, y, d / 2 - 0.02)), top_colour)
            a.add(capsule((xb - bw * 0.2, y + fh * 0.25, d / 2 - 0.008), (xb + bw * 0.2, y + fh * 0.25, d / 2 - 0.008),
                          0.007, 8), handle)
        xo = -sx * (w / 2 - 0.03)
        if rng.random() < 0.5:
            a.add(box((0.03, under + 0.01, d - 0.04), (xo, (under + 0.01) / 2, 0)), frame)
        else:
            for sz in (-1, 1):
                a.add(box((lt, under + 0.01, lt), (xo, (under + 0.01) / 2, sz * (d / 2 - inset))), frame)
        a.add(box((w - bw - 0.06, 0.25, 0.02), (-sx * (bw / 2), under - 0.125, -d / 2 + 0.05)), frame)
    return a


def cabinet(rng: np.random.Generator) -> Assembly:
    """Carcass with a grid of doors and drawers (or open shelves), handles, plinth / legs / top."""
    a = Assembly()
    body = pick_colour(rng, "wood" if rng.random() < 0.6 else "paint")
    front = body if rng.random() < 0.6 else pick_colour(rng, "wood" if rng.random() < 0.5 else "paint")
    handle = pick_colour(rng, "metal")
    kind = rng.choice(["wardrobe", "sideboard", "nightstand", "dresser", "bookcase"])
    w, hgt, d = {
        "wardrobe": (rng.uniform(0.8, 1.6), rng.uniform(1.7, 2.1), rng.uniform(0.5, 0.65)),
        "sideboard": (rng.uniform(1.2, 2.0), rng.uniform(0.6, 0.9), rng.uniform(0.4, 0.55)),
        "nightstand": (rng.uniform(0.4, 0.6), rng.uniform(0.45, 0.65), rng.uniform(0.35, 0.5)),
        "dresser": (rng.uniform(0.8, 1.4), rng.uniform(0.8, 1.3), rng.uniform(0.4, 0.55)),
        "bookcase": (rng.uniform(0.6, 1.2), rng.uniform(0.9, 2.0), rng.uniform(0.25, 0.4)),
    }[kind]
    base = rng.choice(["plinth", "legs", "none"])
    y0 = {"plinth": rng.uniform(0.05, 0.1), "legs": rng.uniform(0.08, 0.2), "none": 0.0}[base]
    carcass = box((w, hgt - y0, d), (0, (hgt + y0) / 2, 0))
    wall = rng.uniform(0.018, 0.03)
    if kind == "bookcase":
        shelves = max(2, int(round((hgt - y0) / rng.uniform(0.3, 0.4))))
        columns = int(rng.integers(1, 3)) if w > 0.9 else 1
        cell_h = (hgt - y0 - wall) / shelves
        cell_w = (w - wall) / columns
        for i in range(columns):
            for j in range(shelves):
                cx = -w / 2 + wall / 2 + cell_w * (i + 0.5)
                cy = y0 + wall / 2 + cell_h * (j + 0.5)
                carcass = carcass - box((cell_w - wall, cell_h - wall, d), (cx, cy, wall))
        a.add(carcass, body)
    else:
        a.add(carcass, body)
        columns = {"wardrobe": int(rng.integers(1, 4)), "sideboard": int(rng.integers(2, 5)),
                   "nightstand": 1, "dresser": int(rng.integers(1, 3))}[kind]
        gap = rng.uniform(0.004, 0.012)
        cw = (w - 2 * wall) / columns
        knob = rng.random() < 0.5
        for i in range(columns):
            cx = -w / 2 + wall + cw * (i + 0.5)
            if kind == "wardrobe" or (kind == "sideboard" and rng.random() < 0.6):
                rows, drawer = 1, False
            elif kind == "nightstand":
                rows, drawer = int(rng.integers(1, 4)), True
            else:
                rows, drawer = int(rng.integers(3, 6)), True
            rh = (hgt - y0 - 2 * wall) / rows
            for j in range(rows):
                cy = y0 + wall + rh * (j + 0.5)
                a.add(box((cw - gap, rh - gap, 0.02), (cx, cy, d / 2 + 0.008)), front)
                if drawer:
                    hx, hy = cx, cy + rh * 0.15
                else:  # door handle near the meeting edge
                    side = -1 if i % 2 == 0 else 1
                    side = side if columns > 1 else 1
                    hx, hy = cx + side * (cw / 2 - 0.05), cy + rh * 0.1
                if knob:
                    a.add(sphere((hx, hy, d / 2 + 0.028), 0.015, 10), handle)
                elif drawer:
                    a.add(capsule((hx - cw * 0.18, hy, d / 2 + 0.024), (hx + cw * 0.18, hy, d / 2 + 0.024), 0.008, 8), handle)
                else:
                    a.add(capsule((hx, hy - rh * 0.12, d / 2 + 0.024), (hx, hy + rh * 0.12, d / 2 + 0.024), 0.008, 8), handle)
    if rng.random() < 0.5:  # top slab with overhang
        over = rng.uniform(0.01, 0.04)
        a.add(bevelled_box((w + 2 * over, 0.03, d + over), 0.006, (0, hgt + 0.015, over / 2)), front)
    if base == "plinth":
        a.add(box((w - 0.04, y0 + 0.001, d - 0.04), (0, y0 / 2, -0.01)), pick_colour(rng, "dark"))
    elif base == "legs":
        legs = pick_colour(rng, "wood" if rng.random() < 0.5 else "metal")
        for sx in (-1, 1):
            for sz in (-1, 1):
                x, z = sx * (w / 2 - 0.05), sz * (d / 2 - 0.05)
                a.add(cone((x + sx * 0.02, 0, z + sz * 0.02), (x, y0 + 0.01, z), 0.012, 0.022, 10), legs)
    return a
