"""Airplane generator: fuselage, wings, tail, optional engines or propellers (nose towards +z)."""

from __future__ import annotations

import numpy as np

from render.shapes.primitives import (
    Assembly,
    affine,
    box,
    cone,
    cylinder,
    ellipsoid,
    extrusion,
    lathe,
    pick_colour,
)


def _rot_z(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])


def fuselage_profile(length: float, radius: float, nose: float, tail: float, tail_radius: float,
                     n: int = 8) -> np.ndarray:
    """Closed (r, z) profile of a fuselage from the tail (z = 0) to the nose (z = length)."""
    pts = [[0.0, 0.0], [tail_radius, 0.0]]
    for s in np.linspace(0, 1, n)[1:]:  # tail cone: radius grows smoothly
        pts.append([tail_radius + (radius - tail_radius) * np.sin(s * np.pi / 2), tail * length * s])
    for s in np.linspace(0, 1, n)[1:-1]:  # nose: a quarter ellipse
        q = s * np.pi / 2
        pts.append([radius * np.cos(q), length * (1 - nose) + nose * length * np.sin(q)])
    pts.append([0.0, length])
    return np.asarray(pts)


def _half_wing(root_chord: float, taper: float, span: float, sweep_deg: float) -> np.ndarray:
    """Plan (x, z) of a right wing half: root at x = 0 (chord centred on z = 0), tip at x = span."""
    le = root_chord / 2
    tip_le = le - span * np.tan(np.radians(sweep_deg))
    return np.array([[-0.01, le], [span, tip_le], [span, tip_le - root_chord * taper], [-0.01, -le]])


def _wing_pair(a: Assembly, plan: np.ndarray, thickness: float, centre: tuple, dihedral: float,
               colour: tuple) -> None:
    half = extrusion(plan, thickness, "xz")
    a.add_mirrored(affine(half, _rot_z(dihedral), centre), colour)


def airplane(rng: np.random.Generator) -> Assembly:
    """Airliner, business jet, fighter or propeller plane."""
    a = Assembly()
    body = pick_colour(rng, "paint" if rng.random() < 0.3 else "plastic")
    trim = pick_colour(rng, rng.choice(["paint", "metal"]))
    kind = rng.choice(["airliner", "airliner", "bizjet", "fighter", "prop"])
    length = 1.0
    radius = length * {"airliner": rng.uniform(0.045, 0.065), "bizjet": rng.uniform(0.04, 0.055),
                       "fighter": rng.uniform(0.035, 0.05), "prop": rng.uniform(0.04, 0.06)}[kind]
    nose = rng.uniform(0.06, 0.12) if kind != "fighter" else rng.uniform(0.2, 0.3)
    tail = rng.uniform(0.2, 0.3)
    profile = fuselage_profile(length, radius, nose, tail, radius * rng.uniform(0.1, 0.35))
    z0 = -length / 2
    a.add(lathe(profile, (0, 0, z0), (0, 0, 1), segments=24), body)
    # main wing
    if kind == "fighter":
        chord, taper, span, sweep = rng.uniform(0.35, 0.5), rng.uniform(0.05, 0.25), rng.uniform(0.2, 0.3), rng.uniform(40, 60)
        wz, wy = -rng.uniform(0.05, 0.15), rng.uniform(-0.3, 0.1) * radius
    else:
        chord, taper, span = rng.uniform(0.12, 0.2), rng.uniform(0.25, 0.5), rng.uniform(0.4, 0.6)
        sweep = rng.uniform(20, 35) if kind in ("airliner", "bizjet") else rng.uniform(0, 8)
        wz = rng.uniform(-0.05, 0.08)
        wy = {"airliner": -0.5, "bizjet": -0.5, "prop": rng.choice([-0.5, 0.85])}[kind] * radius
    wt = chord * rng.uniform(0.06, 0.1)
    dihedral = rng.uniform(0, 7) if wy < 0 else rng.uniform(-2, 2)
    _wing_pair(a, _half_wing(chord, taper, span, sweep), wt, (0, wy, wz), dihedral, body)
    # tail: fin(s) and horizontal stabilisers
    fin_h = radius * rng.uniform(2.0, 3.2)
    fin_c = rng.uniform(0.1, 0.16)
    fin_sweep = rng.uniform(25, 50)
    tail_z = z0 + fin_c / 2 + 0.01
    fin_plan = np.array([[tail_z - fin_c / 2, 0.0], [tail_z + fin_c / 2, 0.0],
                         [tail_z + fin_c / 2 - fin_h * np.tan(np.radians(fin_sweep)) + fin_c * 0.1, fin_h],
                         [tail_z - fin_c / 2 - fin_h * np.tan(np.radians(fin_sweep)) * 0.6 + fin_c * 0.35, fin_h]])
    fin_plan[:, 1] += radius * 0.3
    fin_t = fin_c * 0.08
    twin = kind == "fighter" and rng.random() < 0.6
    if twin:
        for sx in (-1, 1):
            fin = extrusion(fin_plan - [0, radius * 0.3], fin_t, "zy")
            a.add(affine(fin, _rot_z(sx * -15), (sx * radius * 0.5, 0, 0)), trim)
    else:
        a.add(extrusion(fin_plan, fin_t, "zy"), trim)
    t_tail = kind == "bizjet" or (kind == "prop" and rng.random() < 0.3)
    stab_y = radius * 0.3 + fin_h * 0.95 if t_tail else rng.uniform(-0.1, 0.4) * radius
    stab_z = tail_z - (fin_h * np.tan(np.radians(fin_sweep)) * 0.7 if t_tail else 0.0)
    stab_span = span * rng.uniform(0.3, 0.42) if kind != "fighter" else span * rng.uniform(0.5, 0.7)
    _wing_pair(a, _half_wing(fin_c * 0.9, rng.uniform(0.4, 0.7), stab_span, sweep * 0.9), fin_t,
               (0, stab_y, stab_z), rng.uniform(0, 5), trim if t_tail else body)
    # cockpit glazing
    glass = pick_colour(rng, "glass")
    if kind in ("fighter", "prop"):
        a.add(ellipsoid((0, radius * 0.75, length / 2 - nose * length - 0.03), (radius * 0.6, radius * 0.55, 0.09)), glass)
    else:
        a.add(ellipsoid((0, radius * 0.45, length / 2 - nose * length * 0.7), (radius * 0.72, radius * 0.5, 0.03)), glass)
    # propulsion
    nacelle = pick_colour(rng, "metal")
    if kind == "airliner":
        n_pairs = 1 if rng.random() < 0.7 else 2
        er = radius * rng.uniform(0.45, 0.6)
        for k in range(n_pairs):
            x = span * (0.35 if n_pairs == 1 else 0.25 + 0.3 * k)
            zle = wz + chord / 2 - x * np.tan(np.radians(sweep))
            ey = wy + x * np.tan(np.radians(dihedral)) - er * 1.1
            for sx in (-1, 1):
                a.add(cone((sx * x, ey, zle - er * 2.5), (sx * x, ey, zle + er * 1.5), er * 0.6, er, 20), nacelle)
                a.add(box((wt, er * 1.2, er * 2.0), (sx * x, ey + er * 0.8, zle - er * 0.5)), body)
    elif kind == "bizjet":
        er = radius * rng.uniform(0.4, 0.5)
        for sx in (-1, 1):
            x = sx * (radius + er * 1.2)
            a.add(cone((x, radius * 0.4, z0 + 0.12), (x, radius * 0.4, z0 + 0.12 + er * 5), er * 0.7, er, 20), nacelle)
            a.add(box((abs(x), er * 0.4, er * 2), (x / 2, radius * 0.4, z0 + 0.12 + er * 2.5)), body)
    elif kind == "fighter":
        for sx in (-1, 1):
            a.add(box((radius * 0.7, radius * 1.1, 0.3), (sx * radius * 0.9, -radius * 0.2, -0.05)), body)
        a.add(cylinder((0, 0, z0 - 0.02), (0, 0, z0 + 0.05), radius * 0.6, 16), nacelle)
    else:  # propellers: on the nose, or one per wing
        blades = int(rng.integers(2, 5))
        hubs = [(0.0, 0.0, length / 2)] if rng.random() < 0.6 else [
            (sx * span * 0.3, wy + span * 0.3 * np.tan(np.radians(dihedral)) - radius * 0.2, wz + chord / 2 + 0.05)
            for sx in (-1, 1)]
        for hx, hy, hz in hubs:
            if hx != 0.0:
                a.add(cylinder((hx, hy, hz - chord - 0.05), (hx, hy, hz), radius * 0.4, 16), nacelle)
            a.add(cone((hx, hy, hz - 0.01), (hx, hy, hz + 0.04), radius * 0.35, 0.002, 16), trim)
            blade_len = radius * rng.uniform(2.2, 3.2)
            for b in range(blades):
                q = 180.0 * 2 * b / blades + 15
                blade = box((radius * 0.3, blade_len, 0.006), (0, blade_len / 2, 0))
                a.add(affine(blade, _rot_z(q), (hx, hy, hz + 0.01)), pick_colour(rng, "dark"))
    return a
