"""Generators for display, lamp, loudspeaker, telephone (metres; up +y, front +z)."""

from __future__ import annotations

import numpy as np

from render.shapes.primitives import (
    Assembly,
    bevelled_box,
    box,
    capsule,
    cone,
    cylinder,
    ellipsoid,
    extrusion,
    hull,
    lathe,
    pick_colour,
    sphere,
    sweep,
    torus,
)


def rounded_rectangle(width: float, height: float, radius: float, n: int = 6) -> np.ndarray:
    """Outline (4n, 2) of a ``width`` x ``height`` rectangle with corner ``radius``, centred."""
    r = min(radius, 0.499 * min(width, height))
    pts = []
    for cx, cy, start in ((width / 2 - r, height / 2 - r, 0), (-width / 2 + r, height / 2 - r, 90),
                          (-width / 2 + r, -height / 2 + r, 180), (width / 2 - r, -height / 2 + r, 270)):
        t = np.radians(np.linspace(start, start + 90, n))
        pts.append(np.stack([cx + r * np.cos(t), cy + r * np.sin(t)], axis=1))
    return np.concatenate(pts)


def display(rng: np.random.Generator) -> Assembly:
    """Flat panel (or CRT) with a dark screen, on a neck and a foot, a V stand, or none."""
    a = Assembly()
    shell = pick_colour(rng, "plastic" if rng.random() < 0.7 else "metal")
    glass = pick_colour(rng, "glass")
    aspect = rng.choice([16 / 9, 16 / 10, 4 / 3, 21 / 9])
    sw = rng.uniform(0.35, 0.8)
    sh = sw / aspect
    bezel = rng.uniform(0.008, 0.04)
    crt = rng.random() < 0.15
    pt = rng.uniform(0.02, 0.05)
    stand = rng.choice(["neck", "neck", "feet", "pillar", "none"]) if not crt else "none"
    cy = {"neck": rng.uniform(0.12, 0.25), "feet": rng.uniform(0.05, 0.1), "pillar": rng.uniform(0.15, 0.3),
          "none": 0.02}[stand] + sh / 2 + bezel
    pw, ph = sw + 2 * bezel, sh + 2 * bezel
    if crt:
        depth = sw * rng.uniform(0.7, 1.0)
        back = box((pw * 0.55, ph * 0.55, 0.02), (0, ph / 2 - ph * 0.05, -depth))
        a.add(hull(box((pw, ph, 0.05), (0, ph / 2, -0.025)), back), shell)
        a.add(box((sw, sh, 0.01), (0, ph / 2, 0.003)), glass)
        a.add(box((pw * 0.6, 0.03, depth * 0.6), (0, -0.01, -depth * 0.4)), shell)
        return a
    a.add(bevelled_box((pw, ph, pt), min(0.01, pt / 3), (0, cy, 0)), shell)
    a.add(box((sw, sh, 0.004), (0, cy, pt / 2)), glass)
    if rng.random() < 0.6:  # electronics bulge behind the panel
        a.add(bevelled_box((pw * 0.6, ph * 0.6, pt), pt / 3, (0, cy - ph * 0.05, -pt / 2)), shell)
    if stand == "neck":
        neck_h = cy - 0.01
        a.add(box((rng.uniform(0.04, 0.09), neck_h, 0.02), (0, neck_h / 2, -pt / 2 - 0.005)), shell)
        if rng.random() < 0.5:
            a.add(bevelled_box((pw * rng.uniform(0.3, 0.5), 0.015, rng.uniform(0.15, 0.22)), 0.006,
                               (0, 0.0075, -pt)), shell)
        else:
            a.add(cylinder((0, 0, -pt), (0, 0.015, -pt), rng.uniform(0.08, 0.13), 32), shell)
    elif stand == "pillar":
        a.add(cylinder((0, 0, -pt * 0.8), (0, cy, -pt * 0.8), 0.02, 16), shell)
        a.add(cone((0, 0, -pt * 0.8), (0, 0.02, -pt * 0.8), rng.uniform(0.09, 0.14), 0.06, 32), shell)
    elif stand == "feet":  # a V-shaped foot under each lower corner, seen from the side
        for sx in (-1, 1):
            x = sx * pw * rng.uniform(0.3, 0.42)
            for sz in (-1, 1):
                a.add(capsule((x, cy - ph / 2 + 0.01, 0), (x, 0.006, sz * rng.uniform(0.05, 0.09)), 0.006, 8), shell)
    return a


def _shade_wall(radius: float) -> float:
    return max(0.012, 0.06 * radius)


def _shade(rng: np.random.Generator, radius: float, height: float, style: str) -> np.ndarray:
    """Closed (r, h) profile of a lamp shade: a cup open at h = 0, capped at h = height."""
    wall = _shade_wall(radius)
    if style == "drum":
        top, bottom = radius, radius
    elif style == "cone":
        top, bottom = radius * rng.uniform(0.45, 0.75), radius
    else:  # dome: many points along a quarter ellipse
        t = np.linspace(0, np.pi / 2, 10)
        outer = np.stack([radius * np.cos(t), height * np.sin(t)], axis=1)
        inner = np.stack([(radius - wall) * np.cos(t[::-1]), (height - wall) * np.sin(t[::-1])], axis=1)
        inner[0, 0] = 0.0
        return np.concatenate([outer[:-1], [[0.0, height]], [[0.0, height - wall]], inner[:-1]])
    return np.array([[bottom, 0.0], [top, height], [0.0, height], [0.0, height - wall],
                     [top - wall, height - wall], [bottom - wall, 0.0]])


def lamp(rng: np.random.Generator) -> Assembly:
    """Base, a straight stem, an articulated arm or an arc, and a shade (drum / cone / dome / globe)."""
    a = Assembly()
    metal = pick_colour(rng, "metal" if rng.random() < 0.7 else "dark")
    shade_colour = pick_colour(rng, "shade")
    bulb = pick_colour(rng, "light")
    kind = rng.choice(["table", "table", "floor", "arm", "arc"])
    # base
    base_r = rng.uniform(0.08, 0.16) if kind in ("table", "arm") else rng.uniform(0.15, 0.25)
    base_style = rng.choice(["disc", "square", "tripod"]) if kind != "arc" else "disc"
    if base_style == "disc":
        a.add(cone((0, 0, 0), (0, 0.03, 0), base_r, base_r * rng.uniform(0.6, 1.0), 32), metal)
    elif base_style == "square":
        a.add(bevelled_box((1.6 * base_r, 0.035, 1.6 * base_r), 0.008, (0, 0.0175, 0)), metal)
    if kind in ("table", "floor"):
        height = rng.uniform(0.35, 0.6) if kind == "table" else rng.uniform(1.2, 1.7)
        style = rng.choice(["drum", "cone", "cone", "dome"])
        sr = rng.uniform(0.12, 0.2) if kind == "table" else rng.uniform(0.18, 0.28)
        sh = sr * rng.uniform(0.7, 1.2) if style != "dome" else sr * rng.uniform(0.5, 0.8)
        stem_r = rng.uniform(0.008, 0.02)
        if base_style == "tripod":
            for k in range(3):
                q = 2 * np.pi * k / 3
                a.add(capsule((base_r * 1.5 * np.cos(q), 0.01, base_r * 1.5 * np.sin(q)),
                              (0, height * 0.45, 0), stem_r, 8), metal)
        if kind == "table" and base_style != "tripod" and rng.random() < 0.5:  # vase body
            vr = rng.uniform(0.06, 0.11)
            vh = height * rng.uniform(0.4, 0.6)
            prof = np.array([[0, 0], [vr * 0.6, 0], [vr, vh * 0.4], [vr * 0.8, vh * 0.8], [vr * 0.3, vh], [0, vh]])
            a.add(lathe(prof, (0, 0.02, 0), segments=28), pick_colour(rng, "paint"))
        a.add(cylinder((0, 0.01, 0), (0, height + sh - 0.005, 0), stem_r, 12), metal)
        shade_base = height - sh * 0.1 if style != "dome" else height
        a.add(lathe(_shade(rng, sr, sh, style), (0, shade_base, 0), segments=32), shade_colour)
        a.add(sphere((0, shade_base + sh * 0.45, 0), min(sr * 0.3, 0.04), 12), bulb)
        if kind == "floor" and rng.random() < 0.4:  # reading light on a side arm
            p = np.array([0, height * 0.6, 0])
            q = p + np.array([0.18, 0.1, 0.1])
            a.add(capsule(p, q, stem_r * 0.8, 8), metal)
            a.add(cone(q + [0, 0.05, 0], q - [0, 0.03, 0], 0.02, 0.06, 20), shade_colour)
        return a
    if kind == "arm":  # articulated desk lamp
        r = rng.uniform(0.008, 0.014)
        a1, a2 = rng.uniform(0.25, 0.4), rng.uniform(0.25, 0.4)
        q1 = np.radians(rng.uniform(60, 85))
        q2 = np.radians(rng.uniform(-25, 15))
        turn = np.radians(rng.uniform(-40, 40))
        fwd = np.array([np.sin(turn), 0, np.cos(turn)])
        p0 = np.array([0, 0.04, 0])
        p1 = p0 + a1 * (np.cos(q1) * -fwd + np.array([0, np.sin(q1), 0]))
        p2 = p1 + a2 * (np.cos(q2) * fwd + np.array([0, np.sin(q2), 0]))
        a.add(sphere(p0, r * 2, 10), metal)
        for start, end in ((p0, p1), (p1, p2)):
            a.add(capsule(start, end, r, 8), metal)
            a.add(capsule(start + [0.02, 0, 0], end + [0.02, 0, 0], r * 0.6, 6), metal)
        a.add(sphere(p1, r * 1.8, 10), metal)
        sr, sh = rng.uniform(0.06, 0.11), rng.uniform(0.08, 0.15)
        down = np.array([0, -1.0, 0]) * 0.8 + fwd * 0.4
        down /= np.linalg.norm(down)
        opening = p2 + down * sh * 0.9
        a.add(lathe(_shade(rng, sr, sh, rng.choice(["cone", "dome"])), opening, -down, segments=28), shade_colour)
        bulb_r = sr * 0.35
        a.add(sphere(opening - down * (sh - _shade_wall(sr) - 0.7 * bulb_r), bulb_r, 12), bulb)
        return a
    # arc floor lamp: a mast, then an arc over the top that droops down to a hanging shade
    mast, bend = rng.uniform(0.9, 1.3), rng.uniform(0.4, 0.6)
    q = np.linspace(0, np.pi * 0.85, 14)
    over = np.stack([np.zeros_like(q), mast + bend * np.sin(q), bend * (1 - np.cos(q))], axis=1)
    path = np.concatenate([[[0.0, 0.03, 0.0]], over])
    a.add(sweep(path, rng.uniform(0.01, 0.018), 8), metal)
    end = path[-1]
    sr = rng.uniform(0.15, 0.25)
    sh = sr * rng.uniform(0.5, 0.8)
    opening = end + np.array([0, -sh + 0.01, 0])
    a.add(lathe(_shade(rng, sr, sh, rng.choice(["dome", "cone"])), opening, (0, 1, 0), segments=32), shade_colour)
    a.add(sphere(opening + [0, sh - _shade_wall(sr) - 0.035, 0], 0.05, 12), bulb)
    if base_style != "disc":
        a.add(cone((0, 0, 0), (0, 0.04, 0), base_r, base_r * 0.8, 32), metal)
    return a


def _driver(a: Assembly, centre: np.ndarray, radius: float, cone_colour: tuple, rim_colour: tuple,
            tweeter: bool) -> None:
    x, y, z = centre
    if tweeter:
        a.add(cylinder((x, y, z - 0.005), (x, y, z + 0.004), radius * 1.3, 24), rim_colour)
        a.add(sphere((x, y, z + 0.004), radius * 0.7, 14), cone_colour)
        return
    a.add(torus(radius, radius * 0.1, (x, y, z + 0.002), (0, 0, 1), 32, 8), rim_colour)
    a.add(cone((x, y, z - 0.02), (x, y, z + 0.001), radius * 0.35, radius * 1.02, 32), cone_colour)
    a.add(sphere((x, y, z - 0.01), radius * 0.3, 12), cone_colour)


def loudspeaker(rng: np.random.Generator) -> Assembly:
    """Cabinet (tower / bookshelf / cube / rounded) with recessed drivers, ports, feet or a stand."""
    a = Assembly()
    body = pick_colour(rng, "wood" if rng.random() < 0.4 else rng.choice(["dark", "plastic", "paint"]))
    cone_colour = pick_colour(rng, "dark" if rng.random() < 0.7 else "metal")
    rim = pick_colour(rng, "metal" if rng.random() < 0.5 else "dark")
    kind = rng.choice(["tower", "bookshelf", "bookshelf", "cube", "column"])
    w, h, d = {
        "tower": (rng.uniform(0.18, 0.3), rng.uniform(0.8, 1.1), rng.uniform(0.22, 0.35)),
        "bookshelf": (rng.uniform(0.15, 0.25), rng.uniform(0.25, 0.4), rng.uniform(0.18, 0.3)),
        "cube": (s := rng.uniform(0.3, 0.45), s * rng.uniform(0.95, 1.1), s),
        "column": (rng.uniform(0.1, 0.14), rng.uniform(0.6, 1.0), rng.uniform(0.1, 0.14)),
    }[kind]
    stand = kind == "bookshelf" and rng.random() < 0.35
    y0 = rng.uniform(0.5, 0.7) if stand else rng.uniform(0.0, 0.03)
    cabinet = bevelled_box((w, h, d), rng.uniform(0.003, 0.03), (0, y0 + h / 2, 0))
    # driver layout, top to bottom
    wr = min(w * rng.uniform(0.33, 0.44), 0.16)
    n_woofers = {"tower": int(rng.integers(2, 4)), "bookshelf": 1, "cube": 1, "column": int(rng.integers(3, 6))}[kind]
    if kind == "cube":
        wr = w * rng.uniform(0.35, 0.42)
    if kind == "column":
        wr = w * 0.38
    front = d / 2
    drivers = []
    y = y0 + h - 0.03
    if kind != "cube":
        tr = min(0.018, wr * 0.5)
        y -= tr * 1.5
        drivers.append((np.array([0, y, front]), tr, True))
        y -= tr * 1.5
    for _ in range(n_woofers):
        y -= wr * 1.15
        if y - wr < y0:
            break
        drivers.append((np.array([0, y, front]), wr, False))
        y -= wr * 1.15
    if kind == "cube":
        drivers = [(np.array([0, y0 + h / 2, front]), wr, False)]
    for c, r, _ in drivers:
        cabinet = cabinet - cylinder(c - [0, 0, 0.012], c + [0, 0, 0.05], r * 1.05, 32)
    if rng.random() < 0.6 and y - y0 > 0.06:  # bass reflex port
        port_y = y0 + max(0.04, (y - y0) / 2)
        cabinet = cabinet - cylinder((0, port_y, front - 0.08), (0, port_y, front + 0.05), min(0.025, w * 0.15), 20)
    a.add(cabinet, body)
    for c, r, tw in drivers:
        _driver(a, c - [0, 0, 0.012], r, cone_colour, rim, tw)
    if stand:
        col = pick_colour(rng, "metal")
        a.add(box((w * 0.8, 0.02, d * 0.8), (0, y0 - 0.01, 0)), col)
        a.add(box((0.06, y0, 0.06), (0, y0 / 2, 0)), col)
        a.add(box((w * 1.2, 0.02, d * 1.1), (0, 0.01, 0)), col)
    elif y0 > 0.005:
        for sx in (-1, 1):
            for sz in (-1, 1):
                a.add(cone((sx * w * 0.3, 0, sz * d * 0.3), (sx * w * 0.3, y0 + 0.01, sz * d * 0.3),
                           0.004, 0.012, 10), rim)
    return a


def telephone(rng: np.random.Generator) -> Assembly:
    """Mostly smartphones (upright slab, screen +z, camera bump); also keypad and desk phones."""
    a = Assembly()
    shell = pick_colour(rng, rng.choice(["plastic", "metal", "dark"]))
    glass = pick_colour(rng, "glass")
    kind = rng.choice(["smart", "smart", "smart", "feature", "desk"])
    if kind in ("smart", "feature"):
        h = rng.uniform(0.12, 0.16) if kind == "smart" else rng.uniform(0.1, 0.13)
        w = h * rng.uniform(0.45, 0.55)
        t = rng.uniform(0.007, 0.012) if kind == "smart" else rng.uniform(0.012, 0.02)
        outline = rounded_rectangle(w, h, w * rng.uniform(0.08, 0.2))
        a.add(extrusion(outline, t, "xy").translate((0, h / 2, 0)), shell)
        margin = w * rng.uniform(0.03, 0.07)
        if kind == "smart":
            chin = rng.uniform(0.0, 0.12) * h
            sh = h - 2 * margin - chin
            screen = extrusion(rounded_rectangle(w - 2 * margin, sh, w * 0.08), 0.001, "xy")
            a.add(screen.translate((0, margin + chin + sh / 2, t / 2 + 0.0003)), glass)
            if chin > 0.06 * h:
                a.add(cylinder((0, margin + chin / 2, t / 2 - 0.0005), (0, margin + chin / 2, t / 2 + 0.0008),
                               chin * 0.3, 20), pick_colour(rng, "dark"))
            bump = rng.choice(["corner", "strip", "round"])
            lenses = int(rng.integers(1, 4))
            bx = -w / 2 + margin + w * 0.15 if bump != "strip" else 0.0
            by = h - margin - w * 0.2
            if bump == "corner":
                a.add(extrusion(rounded_rectangle(w * 0.3, w * 0.15 * (lenses + 1), w * 0.06), 0.002, "xy")
                      .translate((bx, by - w * 0.07 * (lenses - 1), -t / 2 - 0.0008)), shell)
            elif bump == "strip":
                a.add(box((w - 2 * margin, w * 0.25, 0.0015), (0, by, -t / 2 - 0.0005)), pick_colour(rng, "dark"))
            for k in range(lenses):
                ly = by - k * w * 0.14
                lx = bx if bump != "strip" else -w * 0.25 + k * w * 0.18
                a.add(cylinder((lx, ly, -t / 2), (lx, ly, -t / 2 - 0.0025), w * 0.05, 16), pick_colour(rng, "dark"))
            for k in range(int(rng.integers(1, 4))):  # side buttons
                a.add(box((0.0012, h * 0.06, t * 0.4), (w / 2, h * (0.72 - 0.09 * k), 0)), shell)
        else:  # keypad phone: screen on top, a 4 x 3 key grid below
            sh = h * 0.35
            a.add(box((w - 2 * margin, sh, 0.001), (0, h - margin - sh / 2, t / 2 + 0.0003)), glass)
            key = pick_colour(rng, "plastic")
            kw, kh = (w - 2 * margin) / 3, (h - sh - 3 * margin) / 5
            for i in range(3):
                for j in range(5):
                    a.add(bevelled_box((kw * 0.8, kh * 0.7, 0.002), 0.0008,
                                       (-w / 2 + margin + kw * (i + 0.5), margin + kh * (j + 0.5), t / 2 + 0.0006)), key)
        return a
    # desk phone: sloped base, handset resting on top, keypad
    bw, bd = rng.uniform(0.16, 0.22), rng.uniform(0.16, 0.22)
    back_h, front_h = rng.uniform(0.06, 0.09), rng.uniform(0.025, 0.04)
    profile = np.array([[-bd / 2, 0], [bd / 2, 0], [bd / 2, front_h], [-bd / 2, back_h]])
    a.add(extrusion(profile, bw, "zy"), shell)
    key = pick_colour(rng, "plastic")
    slope = np.arctan2(back_h - front_h, bd)
    for i in range(3):
        for j in range(4):
            z = bd / 2 - 0.02 - j * 0.018
            y = front_h + (bd / 2 - z) * np.tan(slope) + 0.001
            a.add(box((0.014, 0.004, 0.012), (bw * 0.15 + (i - 1) * 0.018, y, z)), key)
    hx = -bw * 0.22
    a.add(capsule((hx, back_h + 0.004, -bd / 2 + 0.02), (hx, front_h + 0.015, bd / 2 - 0.02), 0.014, 12), shell)
    for zz in (-bd / 2 + 0.02, bd / 2 - 0.02):
        yy = back_h + 0.004 if zz < 0 else front_h + 0.015
        a.add(ellipsoid((hx, yy + 0.004, zz), (0.024, 0.014, 0.028), 16), shell)
    return a
