"""Seating generators: chair, sofa, bench (metres; up +y, the sitter faces +z)."""

from __future__ import annotations

import numpy as np

from render.shapes.primitives import (
    Assembly,
    affine,
    bevelled_box,
    box,
    capsule,
    cone,
    cylinder,
    extrusion,
    pick_colour,
    sphere,
    sweep,
)


def _rot_x(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])


def _rounded_top_panel(width: float, height: float, thickness: float, n: int = 10) -> np.ndarray:
    """Front-view outline (M, 2) of a panel whose top is an elliptic arc."""
    bulge = min(0.35 * height, 0.5 * width)
    t = np.linspace(0, np.pi, n)
    top = np.stack([width / 2 * np.cos(t), height - bulge + bulge * np.sin(t)], axis=1)
    return np.concatenate([[[width / 2, 0.0]], top, [[-width / 2, 0.0]]])


def _frame_colours(rng: np.random.Generator) -> tuple[tuple, tuple]:
    frame = pick_colour(rng, "wood" if rng.random() < 0.6 else "metal")
    cushion = pick_colour(rng, "fabric") if rng.random() < 0.6 else frame
    return frame, cushion


def chair(rng: np.random.Generator) -> Assembly:
    """Seat, legs (four / tapered / sled / office pedestal / cantilever / panels), back, arms."""
    a = Assembly()
    frame, cushion = _frame_colours(rng)
    w, d, h = rng.uniform(0.40, 0.58), rng.uniform(0.40, 0.55), rng.uniform(0.40, 0.50)
    t = rng.uniform(0.03, 0.08)
    legs = rng.choice(["four", "four", "tapered", "sled", "pedestal", "cantilever", "panels"])
    lt = rng.uniform(0.025, 0.05)  # leg thickness
    a.add(bevelled_box((w, t, d), rng.uniform(0.004, t / 2), (0, h - t / 2, 0)), cushion)
    under = h - t
    inset = lt / 2 + rng.uniform(0.0, 0.03)
    corners = [(sx * (w / 2 - inset), sz * (d / 2 - inset)) for sx in (-1, 1) for sz in (-1, 1)]
    if legs in ("four", "tapered"):
        round_legs = rng.random() < 0.5
        splay = rng.uniform(0.0, 0.05) if legs == "tapered" else 0.0
        for x, z in corners:
            top, foot = (x, under + 0.01, z), (x + np.sign(x) * splay, 0.0, z + np.sign(z) * splay)
            if legs == "tapered":
                a.add(cone(foot, top, lt * 0.3, lt * 0.6, 12), frame)
            elif round_legs:
                a.add(cylinder(foot, top, lt / 2, 12), frame)
            else:
                a.add(box((lt, under + 0.01, lt), (x, (under + 0.01) / 2, z)), frame)
        if legs == "four" and rng.random() < 0.5:  # stretchers
            y = rng.uniform(0.08, 0.2)
            for sx in (-1, 1):
                a.add(box((lt * 0.6, lt * 0.6, d - 2 * inset), (sx * (w / 2 - inset), y, 0)), frame)
            a.add(box((w - 2 * inset, lt * 0.6, lt * 0.6), (0, y, 0)), frame)
    elif legs == "sled":
        r = rng.uniform(0.008, 0.015)
        for sx in (-1, 1):
            x = sx * (w / 2 - 0.06)
            a.add(sweep(np.array([(x, under, d / 2 - 0.05), (x, r, d / 2), (x, r, -d / 2),
                                  (x, under, -d / 2 + 0.05)]), r), frame)
    elif legs == "pedestal":
        metal = pick_colour(rng, "metal")
        a.add(cylinder((0, 0.08, 0), (0, under + 0.01, 0), rng.uniform(0.02, 0.035), 16), metal)
        spokes, reach = int(rng.integers(4, 6)), rng.uniform(0.25, 0.33)
        for k in range(spokes):
            ang = 2 * np.pi * k / spokes
            end = (reach * np.sin(ang), 0.05, reach * np.cos(ang))
            a.add(capsule((0, 0.07, 0), end, 0.018, 8), metal)
            a.add(sphere((end[0], 0.025, end[2]), 0.025, 10), pick_colour(rng, "dark"))
        a.add(box((0.16, 0.04, 0.16), (0, under - 0.015, 0)), metal)
    elif legs == "cantilever":
        r = rng.uniform(0.009, 0.014)
        for sx in (-1, 1):
            x = sx * (w / 2 - 0.06)
            a.add(sweep(np.array([(x, under - r * 0.5, -d / 2 + 0.05), (x, under - r * 0.5, d / 2 - 0.02),
                                  (x, r, d / 2 - 0.08), (x, r, -d / 2 - 0.02)]), r), frame)
    else:  # solid side panels
        for sx in (-1, 1):
            a.add(box((lt, under + 0.01, d * 0.9), (sx * (w / 2 - lt / 2), (under + 0.01) / 2, 0)), frame)
    # Back, built around a pivot at the rear of the seat, then tilted backwards.
    back_h = rng.uniform(0.30, 0.55)
    bt = rng.uniform(0.02, 0.06)
    tilt = rng.uniform(0.0, 16.0)
    style = rng.choice(["panel", "rounded", "slats", "rails", "cushion"])
    parts: list = []
    post = lt * 0.8
    if style == "panel":
        parts.append((bevelled_box((w * rng.uniform(0.85, 1.0), back_h, bt), bt / 3, (0, back_h / 2, 0)), cushion))
    elif style == "rounded":
        outline = _rounded_top_panel(w * rng.uniform(0.8, 1.0), back_h, bt)
        parts.append((extrusion(outline, bt, "xy"), cushion))
    else:
        for sx in (-1, 1):
            parts.append((box((post, back_h, bt), (sx * (w / 2 - post / 2), back_h / 2, 0)), frame))
        rail_h = rng.uniform(0.04, 0.1)
        parts.append((box((w, rail_h, bt), (0, back_h - rail_h / 2, 0)), frame))
        inner = w - 2 * post
        if style == "slats":
            n = int(rng.integers(2, 7))
            sw = inner / (2 * n + 1) * rng.uniform(0.6, 1.4)
            for k in range(n):
                x = -inner / 2 + inner * (k + 0.5) / n
                parts.append((box((sw, back_h - rail_h, bt * 0.6), (x, (back_h - rail_h) / 2, 0)), frame))
        elif style == "rails":
            n = int(rng.integers(1, 4))
            for k in range(n):
                y = (back_h - rail_h) * (k + 1) / (n + 1)
                parts.append((box((inner + 0.002, rail_h * 0.8, bt * 0.6), (0, y, 0)), frame))
        else:
            parts.append((bevelled_box((inner + 0.004, back_h * 0.75, bt * 1.6), bt / 2,
                                       (0, back_h * 0.55, bt * 0.3)), cushion))
    pivot = np.array([0.0, h - 0.01, -d / 2 + bt / 2])
    for solid, colour in parts:
        a.add(affine(solid, _rot_x(-tilt), pivot), colour)
    if rng.random() < 0.35:  # armrests on posts
        ah = rng.uniform(0.18, 0.26)
        aw = rng.uniform(0.04, 0.07)
        for sx in (-1, 1):
            x = sx * (w / 2 - 0.0125)
            a.add(bevelled_box((aw, 0.03, d * 0.85), 0.01, (sx * (w / 2 + aw / 2 - 0.02), h + ah, -d * 0.05)), frame)
            for z in (d * 0.3, -d / 2 + 0.02):
                a.add(box((0.025, ah + 0.02, 0.025), (x, h + ah / 2 - 0.01, z)), frame)
    return a


def sofa(rng: np.random.Generator) -> Assembly:
    """Long base, 1–4 seat and back cushions, arms in varying styles, short legs or plinth; L option."""
    a = Assembly()
    fabric = pick_colour(rng, "fabric")
    cushion = fabric if rng.random() < 0.6 else pick_colour(rng, "fabric")
    leg_colour = pick_colour(rng, "wood" if rng.random() < 0.6 else "metal")
    seats = int(rng.integers(1, 5))
    seat_w = rng.uniform(0.55, 0.75)
    arm = rng.choice(["box", "rolled", "thin", "none"])
    arm_w = {"box": rng.uniform(0.15, 0.25), "rolled": rng.uniform(0.15, 0.22),
             "thin": rng.uniform(0.05, 0.09), "none": 0.0}[arm]
    w = seats * seat_w + 2 * arm_w
    d = rng.uniform(0.8, 1.0)
    leg_h = rng.uniform(0.0, 0.15)
    base_h = rng.uniform(0.18, 0.3)
    back_t = rng.uniform(0.15, 0.25)
    back_top = leg_h + base_h + rng.uniform(0.35, 0.55)
    # base and back frame
    a.add(bevelled_box((w, base_h, d), 0.02, (0, leg_h + base_h / 2, 0)), fabric)
    a.add(bevelled_box((w, back_top - leg_h, back_t), 0.04, (0, (back_top + leg_h) / 2, -d / 2 + back_t / 2)), fabric)
    seat_y = leg_h + base_h
    ct = rng.uniform(0.1, 0.16)
    for k in range(seats):
        x = -w / 2 + arm_w + seat_w * (k + 0.5)
        a.add(bevelled_box((seat_w - 0.01, ct, d - back_t - 0.02), 0.04, (x, seat_y + ct / 2 - 0.01,
                                                                          back_t / 2)), cushion)
        if rng.random() < 0.8:
            bh = back_top - seat_y - ct
            a.add(affine(bevelled_box((seat_w - 0.01, bh, 0.14), 0.05, (0, bh / 2, 0.07)), _rot_x(-8),
                         (x, seat_y + ct - 0.02, -d / 2 + back_t - 0.03)), cushion)
    if arm != "none":
        arm_top = seat_y + rng.uniform(0.15, 0.3)
        for sx in (-1, 1):
            x = sx * (w / 2 - arm_w / 2)
            if arm == "rolled":
                a.add(box((arm_w, arm_top - leg_h - arm_w / 2, d), (x, (arm_top - arm_w / 2 + leg_h) / 2, 0)), fabric)
                a.add(cylinder((x - arm_w / 2 - 0.01, arm_top - arm_w / 2, -d / 2 + 0.001),
                               (x - arm_w / 2 - 0.01, arm_top - arm_w / 2, d / 2), arm_w / 2 + 0.01, 20).translate(
                    (arm_w / 2 + 0.01, 0, 0)), fabric)
            else:
                a.add(bevelled_box((arm_w, arm_top - leg_h, d), 0.02, (x, (arm_top + leg_h) / 2, 0)), fabric)
    if rng.random() < 0.25:  # chaise longue: an L extension at one end
        sx = rng.choice([-1, 1])
        ext = rng.uniform(0.5, 0.8)
        cw = seat_w
        x = sx * (w / 2 - arm_w - cw / 2)
        a.add(bevelled_box((cw, base_h, ext), 0.02, (x, leg_h + base_h / 2, d / 2 + ext / 2 - 0.02)), fabric)
        a.add(bevelled_box((cw - 0.01, ct, ext), 0.04, (x, seat_y + ct / 2 - 0.01, d / 2 + ext / 2 - 0.04)), cushion)
    if leg_h > 0.03:
        lt = rng.uniform(0.03, 0.06)
        for sx in (-1, 1):
            for sz in (-1, 1):
                x, z = sx * (w / 2 - 0.06), sz * (d / 2 - 0.06)
                a.add(cone((x, 0, z), (x, leg_h + 0.01, z), lt * 0.35, lt * 0.5, 12), leg_colour)
    else:
        a.add(box((w - 0.06, 0.03, d - 0.06), (0, 0.015, 0)), leg_colour)
    return a


def bench(rng: np.random.Generator) -> Assembly:
    """Long seat (plank or slats), legs / end panels / trestles / tube frames, optional back and arms."""
    a = Assembly()
    frame = pick_colour(rng, "metal" if rng.random() < 0.5 else "wood")
    wood = pick_colour(rng, "wood")
    w, d, h = rng.uniform(1.0, 2.0), rng.uniform(0.3, 0.55), rng.uniform(0.4, 0.48)
    t = rng.uniform(0.03, 0.06)
    if rng.random() < 0.5:
        a.add(bevelled_box((w, t, d), 0.008, (0, h - t / 2, 0)), wood)
    else:
        n = int(rng.integers(3, 7))
        gap = rng.uniform(0.005, 0.02)
        sd = (d - (n - 1) * gap) / n
        for k in range(n):
            a.add(box((w, t, sd), (0, h - t / 2, -d / 2 + sd / 2 + k * (sd + gap))), wood)
        a.add(box((w * 0.92, 0.03, d * 0.9), (0, h - t - 0.012, 0)), frame)
    style = rng.choice(["legs", "panels", "trestle", "tube"])
    under = h - t
    end_x = w / 2 - rng.uniform(0.04, 0.2)
    if style == "legs":
        lt = rng.uniform(0.035, 0.06)
        xs = [-end_x, end_x] + ([0.0] if w > 1.6 else [])
        for x in xs:
            for sz in (-1, 1):
                a.add(box((lt, under + 0.01, lt), (x, (under + 0.01) / 2, sz * (d / 2 - lt))), frame)
        y = rng.uniform(0.1, 0.2)
        for sz in (-1, 1):
            a.add(box((2 * end_x, 0.04, 0.03), (0, y, sz * (d / 2 - lt))), frame)
    elif style == "panels":
        pt = rng.uniform(0.03, 0.06)
        for sx in (-1, 1):
            a.add(box((pt, under + 0.01, d * rng.uniform(0.8, 1.0)), (sx * end_x, (under + 0.01) / 2, 0)), frame)
    elif style == "trestle":
        for sx in (-1, 1):
            x = sx * end_x
            for sz in (-1, 1):
                a.add(capsule((x, 0.02, sz * d * 0.5), (x, under, sz * d * 0.15), 0.025, 10), frame)
            a.add(box((0.05, 0.04, d * 1.05), (x, 0.02, 0)), frame)
    else:
        r = rng.uniform(0.012, 0.02)
        for sx in (-1, 1):
            x = sx * end_x
            a.add(sweep(np.array([(x, under, -d / 2 + 0.03), (x, r, -d / 2 + 0.03), (x, r, d / 2 - 0.03),
                                  (x, under, d / 2 - 0.03)]), r), frame)
    if rng.random() < 0.5:  # backrest with slats on rear posts
        bh = rng.uniform(0.3, 0.45)
        pivot = np.array([0.0, h, -d / 2 + 0.02])
        tilt = -rng.uniform(5, 18)
        for sx in (-1, 1):
            a.add(affine(box((0.04, bh, 0.04), (sx * end_x, bh / 2, 0)), _rot_x(tilt), pivot), frame)
        n = int(rng.integers(2, 5))
        for k in range(n):
            y = bh * (0.25 + 0.7 * k / max(n - 1, 1))
            a.add(affine(box((w, min(0.08, bh / (n + 1)), 0.025), (0, y, 0.03)), _rot_x(tilt), pivot), wood)
        if rng.random() < 0.6:  # armrests
            for sx in (-1, 1):
                a.add(bevelled_box((0.05, 0.03, d * 0.9), 0.01, (sx * end_x, h + 0.22, 0)), frame)
                a.add(box((0.03, 0.23, 0.03), (sx * end_x, h + 0.11, d / 2 - 0.06)), frame)
    return a
