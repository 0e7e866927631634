"""Car and vessel generators (metres; up +y, the front / bow towards +z)."""

from __future__ import annotations

import numpy as np

from render.shapes.primitives import (
    Assembly,
    CrossSection,
    Manifold,
    bevelled_box,
    box,
    cone,
    cylinder,
    extrusion,
    hull,
    pick_colour,
)


def bevelled_prism(profile: np.ndarray, width: float, bevel: float) -> Manifold:
    """A side ``profile`` (N, 2) of (z, y) extruded along x by ``width``, side edges bevelled."""
    inner = np.asarray(CrossSection([profile]).offset(-bevel).to_polygons()[0])
    return hull(extrusion(profile, width - 2 * bevel, "zy"), extrusion(inner, width, "zy"))


def car(rng: np.random.Generator) -> Assembly:
    """Sedan, hatchback, SUV, pickup, van or sports car: body, glazed cabin, wheels, lights."""
    a = Assembly()
    paint = pick_colour(rng, "paint")
    glass = pick_colour(rng, "glass")
    tyre, hub = pick_colour(rng, "dark"), pick_colour(rng, "metal")
    kind = rng.choice(["sedan", "sedan", "hatchback", "suv", "pickup", "van", "sports"])
    length = {"sedan": rng.uniform(4.3, 5.0), "hatchback": rng.uniform(3.7, 4.3), "suv": rng.uniform(4.3, 4.9),
              "pickup": rng.uniform(5.0, 5.6), "van": rng.uniform(4.5, 5.2), "sports": rng.uniform(4.2, 4.6)}[kind]
    width = rng.uniform(1.7, 1.95)
    clear = {"suv": 0.22, "pickup": 0.25, "van": 0.18, "sports": 0.1}.get(kind, 0.15) * rng.uniform(0.9, 1.1)
    belt = clear + {"sports": 0.55, "suv": 0.8, "pickup": 0.8, "van": 0.8}.get(kind, 0.65) * rng.uniform(0.9, 1.1)
    roof = belt + {"sports": 0.4, "suv": 0.75, "pickup": 0.7, "van": 1.0}.get(kind, 0.55) * rng.uniform(0.9, 1.1)
    wheel_r = rng.uniform(0.3, 0.36) if kind not in ("suv", "pickup") else rng.uniform(0.36, 0.42)
    wheel_w = rng.uniform(0.2, 0.26)
    overhang_f, overhang_r = rng.uniform(0.75, 1.0), rng.uniform(0.7, 1.05)
    zf, zr = length / 2, -length / 2
    axle_f, axle_r = zf - overhang_f, zr + overhang_r
    nose_drop = rng.uniform(0.08, 0.2)
    profile = np.array([[zr, clear + 0.05], [zr + 0.15, clear], [zf - 0.2, clear], [zf, clear + 0.12],
                        [zf, belt - nose_drop - 0.05], [zf - 0.25, belt - nose_drop * 0.3], [zr + 0.05, belt],
                        [zr, belt - 0.08]])
    body = bevelled_prism(profile, width, 0.07)
    inner_x = width / 2 - wheel_w - 0.04
    for z in (axle_f, axle_r):  # wheel arches, cut into the sides only
        for sx in (-1, 1):
            body = body - cylinder((sx * inner_x, wheel_r, z), (sx * width, wheel_r, z), wheel_r * 1.12, 28)
    for z in (axle_f, axle_r):
        a.add(cylinder((-width / 2, wheel_r, z), (width / 2, wheel_r, z), 0.05, 10), tyre)
    # greenhouse: glazed hull of a belt-line slab and a narrower roof slab
    if kind == "sedan" or kind == "sports":
        base_r, base_f = axle_r + rng.uniform(0.1, 0.4), axle_f - rng.uniform(0.4, 0.8)
        roof_r = base_r + rng.uniform(0.4, 0.7) + (0.3 if kind == "sports" else 0.0)
    elif kind == "pickup":
        base_r, base_f = axle_r + length * 0.3, axle_f - rng.uniform(0.4, 0.7)
        roof_r = base_r + 0.05
    else:  # hatchback / suv / van: cabin to the back
        base_r, base_f = zr + 0.05, axle_f - (rng.uniform(0.4, 0.8) if kind != "van" else rng.uniform(-0.2, 0.2))
        roof_r = base_r + rng.uniform(0.05, 0.25)
    roof_f = base_f - (roof - belt) * (rng.uniform(1.0, 1.6) if kind != "van" else rng.uniform(0.3, 0.6))
    roof_f = max(roof_f, roof_r + 0.4)
    if kind == "pickup":  # open bed behind the cab
        z0, z1 = zr + 0.08, base_r - 0.05
        body = body - box((width * 0.85, 0.4, z1 - z0), (0, belt, (z0 + z1) / 2))
    a.add(body, paint)
    lower = box((width * 0.92, 0.25, base_f - base_r), (0, belt - 0.125, (base_f + base_r) / 2))
    upper = box((width * 0.78, 0.02, roof_f - roof_r), (0, roof - 0.01, (roof_f + roof_r) / 2))
    a.add(hull(lower, upper), glass)
    a.add(bevelled_box((width * 0.8, 0.05, roof_f - roof_r + 0.04), 0.02, (0, roof, (roof_f + roof_r) / 2)), paint)
    pillar_z = (base_r + base_f) / 2
    a.add(hull(box((width * 0.93, 0.02, 0.1), (0, belt, pillar_z)), box((width * 0.8, 0.02, 0.1), (0, roof - 0.01, pillar_z))), paint)
    # wheels
    for z in (axle_f, axle_r):
        for sx in (-1, 1):
            x = sx * (width / 2 - wheel_w / 2 + 0.02)
            a.add(cylinder((x - wheel_w / 2, wheel_r, z), (x + wheel_w / 2, wheel_r, z), wheel_r, 28), tyre)
            a.add(cylinder((x, wheel_r, z), (x + sx * (wheel_w / 2 + 0.01), wheel_r, z), wheel_r * 0.6, 20), hub)
    # lights and bumpers
    light_y = belt - nose_drop - 0.12
    for sx in (-1, 1):
        a.add(box((0.3, 0.08, 0.04), (sx * width * 0.33, light_y, zf)), pick_colour(rng, "light"))
        a.add(box((0.3, 0.07, 0.04), (sx * width * 0.35, belt - 0.15, zr)), pick_colour(rng, "red"))
    bumper = pick_colour(rng, "dark") if rng.random() < 0.5 else paint
    a.add(bevelled_box((width * 0.98, 0.14, 0.12), 0.03, (0, clear + 0.1, zf - 0.04)), bumper)
    a.add(bevelled_box((width * 0.98, 0.14, 0.12), 0.03, (0, clear + 0.1, zr + 0.04)), bumper)
    return a


def _hull_outline(length: float, beam: float, bow: float, n: int = 10) -> np.ndarray:
    """Plan outline (M, 2) of (x, z): parallel sides aft, a pointed bow over the last ``bow`` part."""
    zb = length / 2 - bow * length
    t = np.linspace(0, 1, n)
    side = np.stack([beam / 2 * np.sqrt(1 - t ** 2) * 0.98 + 0.01 * beam * (1 - t), zb + t * bow * length], axis=1)
    right = np.concatenate([[[beam / 2 * 0.9, -length / 2], [beam / 2, -length / 2 + 0.08 * length]], side])
    left = right[::-1] * [-1, 1]
    return np.concatenate([right, left[1:-1]])


def vessel(rng: np.random.Generator) -> Assembly:
    """Sailboat, motor yacht, cargo ship, warship or open boat: lofted hull plus superstructure."""
    a = Assembly()
    hull_paint = pick_colour(rng, "paint")
    white = pick_colour(rng, "plastic" if rng.random() < 0.7 else "metal")
    kind = rng.choice(["sail", "yacht", "cargo", "warship", "open"])
    length = {"sail": 10.0, "yacht": 14.0, "cargo": 40.0, "warship": 40.0, "open": 5.0}[kind] * rng.uniform(0.85, 1.15)
    beam = length * {"cargo": rng.uniform(0.15, 0.2), "warship": rng.uniform(0.13, 0.17)}.get(kind, rng.uniform(0.22, 0.32))
    depth = beam * rng.uniform(0.35, 0.55)
    deck = extrusion(_hull_outline(length, beam, rng.uniform(0.25, 0.45)), depth * 0.05, "xz").translate((0, depth, 0))
    keel = extrusion(_hull_outline(length * 0.85, beam * rng.uniform(0.25, 0.5), 0.5), depth * 0.05, "xz")
    keel = keel.translate((0, depth * 0.02, -length * 0.05))
    body = hull(deck, keel, box((beam * 0.05, depth * 0.3, 0.01), (0, depth * 0.85, length / 2 + length * 0.02)))
    if kind == "open":  # hollow open boat with thwarts
        outer = body
        body = body - body.scale((0.9, 1.0, 0.94)).translate((0, depth * 0.12, 0))
        wood = pick_colour(rng, "wood")
        for k in range(int(rng.integers(1, 4))):  # thwarts, trimmed to the hull
            z = -length * 0.3 + k * length * 0.25
            a.add(box((beam, depth * 0.08, length * 0.06), (0, depth * 0.7, z)) ^ outer, wood)
    a.add(body, hull_paint)
    if kind != "open":
        a.add(extrusion(_hull_outline(length * 0.98, beam * 0.96, 0.4), depth * 0.04, "xz").translate((0, depth * 1.02, 0)),
              pick_colour(rng, "wood" if kind in ("sail", "yacht") else "metal"))
    top = depth * 1.035
    if kind == "sail":
        cab_l = length * rng.uniform(0.2, 0.35)
        a.add(bevelled_box((beam * 0.5, depth * 0.35, cab_l), depth * 0.05, (0, top + depth * 0.17, -length * 0.05)), white)
        mast_z = length * rng.uniform(0.05, 0.15)
        mast_h = length * rng.uniform(1.0, 1.4)
        a.add(cylinder((0, top, mast_z), (0, top + mast_h, mast_z), length * 0.008, 10), white)
        boom = length * rng.uniform(0.3, 0.4)
        sail = pick_colour(rng, "light")
        a.add(extrusion(np.array([[mast_z - 0.02, top + mast_h * 0.12], [mast_z - boom, top + mast_h * 0.12],
                                  [mast_z - 0.02, top + mast_h * 0.97]]), length * 0.004, "zy"), sail)
        if rng.random() < 0.7:  # jib to the bow
            a.add(extrusion(np.array([[mast_z + 0.03, top + 0.1], [length * 0.45, top + 0.1],
                                      [mast_z + 0.03, top + mast_h * 0.85]]), length * 0.003, "zy"), sail)
    elif kind == "yacht":
        levels = int(rng.integers(1, 4))
        glass = pick_colour(rng, "glass")
        y, l, w = top, length * rng.uniform(0.45, 0.6), beam * 0.8
        z = -length * 0.05
        for k in range(levels):
            h = depth * rng.uniform(0.4, 0.55)
            a.add(hull(box((w, 0.02, l), (0, y + 0.01, z)), box((w * 0.92, 0.02, l * 0.85), (0, y + h, z - l * 0.05))), white)
            a.add(box((w * 0.96, h * 0.35, l * 0.7), (0, y + h * 0.55, z)), glass)
            y, l, w, z = y + h, l * rng.uniform(0.6, 0.8), w * 0.85, z - l * 0.08
    elif kind == "cargo":
        bridge_z = -length * 0.38
        bh = depth * rng.uniform(1.0, 1.6)
        a.add(box((beam * 0.9, bh, length * 0.08), (0, top + bh / 2, bridge_z)), white)
        a.add(box((beam * 1.05, depth * 0.1, length * 0.04), (0, top + bh, bridge_z)), white)
        a.add(cone((0, top, bridge_z - length * 0.07), (0, top + bh * 1.2, bridge_z - length * 0.07), beam * 0.12, beam * 0.1, 16),
              pick_colour(rng, "paint"))
        stacks = int(rng.integers(0, 4))
        bays = int(rng.integers(5, 9))
        cl = length * 0.6 / bays
        for i in range(bays):
            height = depth * 0.3 * int(rng.integers(1, stacks + 2))
            for j in range(2):
                a.add(box((beam * 0.42, height, cl * 0.92), ((j - 0.5) * beam * 0.45, top + height / 2,
                                                               -length * 0.28 + cl * (i + 0.5))), pick_colour(rng, "paint"))
    elif kind == "warship":
        grey = pick_colour(rng, "metal")
        sl = length * rng.uniform(0.25, 0.4)
        sh = depth * rng.uniform(0.8, 1.3)
        a.add(hull(box((beam * 0.7, 0.05, sl), (0, top, -length * 0.05)), box((beam * 0.5, 0.05, sl * 0.7), (0, top + sh, -length * 0.08))), grey)
        a.add(cylinder((0, top + sh, -length * 0.05), (0, top + sh * 2.2, -length * 0.05), beam * 0.04, 10), grey)
        a.add(box((beam * 0.6, beam * 0.04, beam * 0.04), (0, top + sh * 1.9, -length * 0.05)), grey)
        for z in ([length * 0.25] + ([-length * 0.3] if rng.random() < 0.7 else [])):
            tr = beam * rng.uniform(0.15, 0.22)
            a.add(cylinder((0, top, z), (0, top + tr * 0.8, z), tr, 20), grey)
            direction = 1 if z > 0 else -1
            a.add(cylinder((0, top + tr * 0.45, z), (0, top + tr * 0.45, z + direction * tr * 3), tr * 0.12, 10), grey)
        a.add(cone((0, top, -length * 0.2), (0, top + sh * 1.1, -length * 0.2), beam * 0.13, beam * 0.1, 14), grey)
    return a
