"""Rifle generator: stock, receiver, barrel, grip, magazine, optional scope and bipod (muzzle +z)."""

from __future__ import annotations

import numpy as np

from render.shapes.primitives import (
    Assembly,
    bevelled_box,
    box,
    capsule,
    cone,
    cylinder,
    extrusion,
    pick_colour,
    sweep,
)


def rifle(rng: np.random.Generator) -> Assembly:
    """Hunting rifle (wooden stock, bolt), assault rifle (pistol grip, curved magazine) or sniper."""
    a = Assembly()
    kind = rng.choice(["hunting", "assault", "assault", "sniper"])
    metal = pick_colour(rng, "dark" if rng.random() < 0.7 else "metal")
    furniture = pick_colour(rng, "wood") if kind == "hunting" or rng.random() < 0.2 else pick_colour(rng, "dark")
    rw = rng.uniform(0.035, 0.05)  # receiver width
    rh = rng.uniform(0.05, 0.08)
    rl = rng.uniform(0.18, 0.28)
    a.add(bevelled_box((rw, rh, rl), 0.006, (0, 0, 0)), metal)
    barrel_l = rng.uniform(0.35, 0.5) if kind != "sniper" else rng.uniform(0.55, 0.75)
    br = rng.uniform(0.008, 0.013)
    z1 = rl / 2 + barrel_l
    a.add(cylinder((0, rh * 0.15, rl / 2 - 0.01), (0, rh * 0.15, z1), br, 14), metal)
    if rng.random() < 0.6:  # muzzle device
        a.add(cylinder((0, rh * 0.15, z1 - 0.05), (0, rh * 0.15, z1 + 0.01), br * 1.6, 14), metal)
    # fore-end / handguard
    hg_l = barrel_l * rng.uniform(0.4, 0.7)
    if kind == "hunting":
        a.add(bevelled_box((rw * 0.9, rh * 0.7, hg_l), 0.01, (0, -rh * 0.15, rl / 2 + hg_l / 2 - 0.02)), furniture)
    else:
        a.add(cylinder((0, rh * 0.1, rl / 2 - 0.01), (0, rh * 0.1, rl / 2 + hg_l), rw * rng.uniform(0.45, 0.65), 10), furniture)
    # stock: a side profile extruded across
    stock_l = rng.uniform(0.28, 0.38)
    drop = rng.uniform(0.02, 0.08)
    butt_h = rng.uniform(0.11, 0.15)
    zs = -rl / 2
    if kind == "hunting":
        profile = np.array([[zs + 0.03, rh / 2], [zs + 0.03, -rh / 2], [zs - 0.08, -rh / 2 - 0.03],
                            [zs - stock_l, -drop - butt_h], [zs - stock_l, -drop], [zs - 0.1, rh * 0.3]])
    else:
        profile = np.array([[zs + 0.01, rh * 0.4], [zs + 0.01, -rh * 0.3], [zs - stock_l, -drop - butt_h],
                            [zs - stock_l - 0.01, -drop], [zs - stock_l * 0.3, rh * 0.3]])
    a.add(extrusion(profile, rw * rng.uniform(0.7, 0.95), "zy"), furniture)
    # pistol grip and trigger guard
    gz = -rl * 0.25
    if kind != "hunting":
        grip = np.array([[gz + 0.02, -rh / 2 + 0.005], [gz - 0.025, -rh / 2 + 0.005], [gz - 0.06, -rh / 2 - 0.1],
                         [gz - 0.02, -rh / 2 - 0.11]])
        a.add(extrusion(grip, rw * 0.8, "zy"), furniture)
    tz = gz + 0.045
    guard = np.array([(0, -rh / 2, tz - 0.03), (0, -rh / 2 - 0.03, tz - 0.025), (0, -rh / 2 - 0.03, tz + 0.035),
                      (0, -rh / 2, tz + 0.04)])
    a.add(sweep(guard, 0.003, 6), metal)
    a.add(capsule((0, -rh / 2, tz), (0, -rh / 2 - 0.018, tz - 0.005), 0.003, 6), metal)
    # magazine
    mz = rl * 0.2
    if kind == "assault":
        t = np.linspace(0, 1, 6)
        curve = rng.uniform(0.0, 0.06)
        front = np.stack([mz + 0.025 + curve * t ** 2, -rh / 2 + 0.005 - t * rng.uniform(0.12, 0.2)], axis=1)
        back = front[::-1] - [0.05, 0.0]
        a.add(extrusion(np.concatenate([front, back]), rw * 0.7, "zy"), metal)
    elif rng.random() < 0.6:
        mh = rng.uniform(0.03, 0.08)
        a.add(box((rw * 0.7, mh, 0.06), (0, -rh / 2 - mh / 2 + 0.005, mz)), metal)
    if kind == "hunting" or rng.random() < 0.3:  # bolt handle
        a.add(capsule((rw / 2, rh * 0.2, -rl * 0.1), (rw / 2 + 0.04, rh * 0.05 - 0.02, -rl * 0.1 - 0.01), 0.005, 8), metal)
        a.add(cylinder((rw / 2 + 0.035, rh * 0.05 - 0.02, -rl * 0.1 - 0.01), (rw / 2 + 0.05, rh * 0.05 - 0.025, -rl * 0.1 - 0.01),
                       0.009, 10), metal)
    if kind == "sniper" or rng.random() < 0.45:  # scope on two rings
        sr = rng.uniform(0.015, 0.022)
        sy = rh / 2 + sr + rng.uniform(0.01, 0.025)
        sl = rng.uniform(0.22, 0.35)
        s0 = -sl * 0.45
        scope = pick_colour(rng, "dark")
        a.add(cylinder((0, sy, s0), (0, sy, s0 + sl), sr, 16), scope)
        a.add(cone((0, sy, s0 + sl - 0.01), (0, sy, s0 + sl + 0.05), sr, sr * 1.6, 16), scope)
        a.add(cone((0, sy, s0 + 0.01), (0, sy, s0 - 0.04), sr, sr * 1.3, 16), scope)
        for z in (s0 + sl * 0.25, s0 + sl * 0.7):
            a.add(box((rw * 0.6, sy - rh / 2 + 0.002, 0.02), (0, (sy + rh / 2) / 2 - 0.001, z)), metal)
    elif kind == "assault" and rng.random() < 0.6:  # carry handle / rail
        a.add(box((rw * 0.5, 0.02, rl * 0.8), (0, rh / 2 + 0.03, 0)), metal)
        for z in (-rl * 0.35, rl * 0.35):
            a.add(box((rw * 0.5, 0.035, 0.02), (0, rh / 2 + 0.012, z)), metal)
        a.add(box((rw * 0.3, 0.05, 0.015), (0, rh * 0.15 + 0.03, rl / 2 + hg_l + 0.02)), metal)
    if kind == "sniper" and rng.random() < 0.7:  # bipod legs
        bz = rl / 2 + hg_l * 0.9
        for sx in (-1, 1):
            a.add(capsule((0, -0.01, bz), (sx * 0.07, -0.25, bz + 0.06), 0.006, 8), metal)
    return a
