"""RM1.1 sensors and the reference-model processing, compiled with Numba.

One call senses every robot of every arena of a batch: proximity rays against walls, obstacles and
other robots; light with occlusion; ground with its 5-step window; range-and-bearing with 0.85
message loss and the 10-step message buffer; and the per-patch robot counts the objectives need.

Why compiled loops and not numpy: the engine must advance 64 arenas x 20 robots in about 2 ms,
half of which the physics takes. Vectorised numpy spent ~4x the physics on all-pairs geometry and
on testing every ray against every wall; a loop that skips what is out of range (a per-arena cell
list for neighbours, one distance test before casting rays at a wall) does a small fraction of
that work, and its cost per robot stays flat as the swarm grows.

Randomness: the sensors' noise and message loss are counter-based draws, a hash (SplitMix64) of
the arena's 64-bit key (drawn from the arena's seeded ``numpy.random.Generator``), the step, the
robot and the channel. A run thus depends on its own seed only, whatever else shares its batch.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from swarm_envs.observation import ROBOT_RADIUS, SENSOR_ANGLES

PROX_RANGE = 0.05  # m, from the body's edge
RAY_ANGLES = np.radians(11.25 + 45.0 * np.arange(8))  # ARGoS casts the rays here ...
REPORT_ANGLES = SENSOR_ANGLES  # ... and reports them at the e-puck's sensor angles
RAB_RANGE = 0.7  # m, centre to centre
MESSAGE_LOSS = 0.85
RAB_BUFFER = 10  # steps a received message is kept
GROUND_WINDOW = 5  # steps
GROUND_OFFSETS = np.array([[0.03, -0.009], [0.03, 0.0], [0.03, 0.009]])
SENSOR_HEIGHT = 0.03  # m
NOISE = 0.05  # uniform noise half-width on every sensor reading

# Counter-based noise: per-robot channels of the sensor stream, and salts that give the wheels
# and the message loss streams of their own.
_CH_PROX, _CH_LIGHT, _CH_GROUND = 0, 8, 16
_CHANNELS = 19
_SALT_WHEEL = np.uint64(0x5851F42D4C957F2D)
_SALT_RAB = np.uint64(0x14057B7EF767814F)

# Fast-math without the no-NaN / no-inf assumptions: the kernels compare with inf on purpose.
_FAST = {"contract", "arcp", "nsz", "afn", "reassoc"}

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@njit(cache=True, inline="always")
def _u01(key, counter):
    """Uniform [0, 1) from (key, counter): one SplitMix64 output."""
    z = key + np.uint64(counter) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _prox_value(d):
    v = 298.701 * d * d - 36.8961 * d + 1.08212
    return min(1.0, max(0.0, v))


@njit(cache=True)
def wheel_velocities(actions, heading, keys, t, max_speed, axle, dt, noise_sd, out):
    """Body velocities (vx, vy, w) per robot from wheel commands, with multiplicative N(0, 0.05) noise.

    The linear velocity is the chord of the arc the robot would drive in one control step, so an
    unobstructed robot ends the step exactly where differential-drive kinematics put it.
    ``out`` is (B * N, 3), the pymunk.batch layout.
    """
    B, N = heading.shape
    for b in range(B):
        key = keys[b]
        for i in range(N):
            c = (t * N + i) * 2
            u1 = max(_u01(key ^ _SALT_WHEEL, c), 1e-300)
            u2 = _u01(key ^ _SALT_WHEEL, c + 1)
            r = math.sqrt(-2.0 * math.log(u1))
            z0 = r * math.cos(2.0 * math.pi * u2)
            z1 = r * math.sin(2.0 * math.pi * u2)
            vl = min(1.0, max(-1.0, actions[b, i, 0])) * max_speed * (1.0 + noise_sd * z0)
            vr = min(1.0, max(-1.0, actions[b, i, 1])) * max_speed * (1.0 + noise_sd * z1)
            v = 0.5 * (vl + vr)
            w = (vr - vl) / axle
            half = 0.5 * w * dt
            chord = math.sin(half) / half if abs(half) > 1e-9 else 1.0
            a = heading[b, i] + half
            k = b * N + i
            out[k, 0] = v * chord * math.cos(a)
            out[k, 1] = v * chord * math.sin(a)
            out[k, 2] = w


@njit(cache=True, inline="always")
def _ray_segment(ox, oy, ux, uy, length, x0, y0, x1, y1):
    """Distance along the ray to the segment, or inf."""
    ex = x1 - x0
    ey = y1 - y0
    den = ux * ey - uy * ex
    if abs(den) < 1e-12:
        return np.inf
    wx = x0 - ox
    wy = y0 - oy
    tt = (wx * ey - wy * ex) / den
    s = (wx * uy - wy * ux) / den
    if tt >= 0.0 and tt <= length and s >= 0.0 and s <= 1.0:
        return tt
    return np.inf


@njit(cache=True, inline="always")
def _point_segment_dist2(px, py, x0, y0, x1, y1):
    """Squared distance from a point to a segment."""
    ex = x1 - x0
    ey = y1 - y0
    ll = ex * ex + ey * ey
    s = ((px - x0) * ex + (py - y0) * ey) / ll if ll > 0 else 0.0
    s = min(1.0, max(0.0, s))
    dx = x0 + s * ex - px
    dy = y0 + s * ey - py
    return dx * dx + dy * dy


@njit(cache=True, inline="always")
def _segments_cross(ax, ay, bx, by, x0, y0, x1, y1):
    """Fraction along a->b where it crosses segment (x0,y0)-(x1,y1), or -1."""
    rx = bx - ax
    ry = by - ay
    ex = x1 - x0
    ey = y1 - y0
    den = rx * ey - ry * ex
    if abs(den) < 1e-12:
        return -1.0
    wx = x0 - ax
    wy = y0 - ay
    tt = (wx * ey - wy * ex) / den
    s = (wx * ry - wy * rx) / den
    if tt >= 0.0 and tt <= 1.0 and s >= 0.0 and s <= 1.0:
        return tt
    return -1.0


@njit(cache=True, inline="always")
def floor_at(x, y, kinds, params, colors):
    """Grey level of the floor at (x, y): the last patch containing it, else grey."""
    g = 0.5
    for p in range(kinds.shape[0]):
        dx = x - params[p, 0]
        dy = y - params[p, 1]
        if kinds[p] == 0:
            if dx * dx + dy * dy <= params[p, 2] * params[p, 2]:
                g = colors[p]
        else:
            lx = dx * params[p, 4] + dy * params[p, 5]
            ly = -dx * params[p, 5] + dy * params[p, 4]
            if abs(lx) <= params[p, 2] and abs(ly) <= params[p, 3]:
                g = colors[p]
    return g


@njit(cache=True, fastmath=_FAST)
def sense(
    pos,  # (B, N, 2) arena-local positions
    heading,  # (B, N)
    keys,  # (B,) uint64
    t,  # control step index
    segs,  # (S, 4) wall faces x0, y0, x1, y1 (arena-local)
    seg_h,  # (S,) heights
    light,  # (5,) x, y, z, intensity, on
    kinds,  # (P,) 0 circle, 1 rectangle
    params,  # (P, 6) cx, cy, r | half-w, half-h, cos, sin
    colors,  # (P,)
    half_extent,  # half-size of the square that holds the arena (cell list bounds)
    noise,  # half-width of the uniform sensor noise (SPEC: 0.05)
    loss,  # probability that a message is lost (SPEC: 0.85)
    ground_win,  # (B, N, 5, 3) in/out
    rab_ring,  # (B, N, 10, 2) in/out
    obs,  # (B, N, 22) float32 out
    patch_counts,  # (B, P) int64 out: robots whose centre is on each patch
):
    B, N = heading.shape
    S = segs.shape[0]
    P = kinds.shape[0]
    R = ROBOT_RADIUS
    reach = R + PROX_RANGE
    cell = RAB_RANGE
    nc = int(math.ceil(2.0 * half_extent / cell)) + 1
    cell_of = np.empty(N, np.int64)
    start = np.empty(nc * nc + 1, np.int64)
    order = np.empty(N, np.int64)
    fill = np.empty(nc * nc, np.int64)
    hit = np.empty(8)
    ray_x = np.empty(8)
    ray_y = np.empty(8)
    ray_c = np.cos(RAY_ANGLES)
    ray_s = np.sin(RAY_ANGLES)
    rep = REPORT_ANGLES
    slot = t % RAB_BUFFER
    wslot = t % GROUND_WINDOW
    lx, ly, lz, lint, lon = light[0], light[1], light[2], light[3], light[4] > 0.5

    for b in range(B):
        key = keys[b]
        # Cell list of this arena (counting sort by cell).
        start[:] = 0
        for i in range(N):
            cx = min(nc - 1, max(0, int((pos[b, i, 0] + half_extent) / cell)))
            cy = min(nc - 1, max(0, int((pos[b, i, 1] + half_extent) / cell)))
            cell_of[i] = cy * nc + cx
            start[cell_of[i] + 1] += 1
        for c in range(nc * nc):
            start[c + 1] += start[c]
        fill[:] = start[: nc * nc]
        for i in range(N):
            order[fill[cell_of[i]]] = i
            fill[cell_of[i]] += 1
        for p in range(P):
            patch_counts[b, p] = 0

        for i in range(N):
            px = pos[b, i, 0]
            py = pos[b, i, 1]
            h = heading[b, i]
            ch = math.cos(h)
            sh = math.sin(h)
            base_c = (t * N + i) * _CHANNELS
            for k in range(8):  # the rays' directions in the world frame
                ray_x[k] = ch * ray_c[k] - sh * ray_s[k]
                ray_y[k] = sh * ray_c[k] + ch * ray_s[k]
            # --- proximity: nearest hit along each ray ------------------------------------
            hit[:] = np.inf
            for s in range(S):
                if _point_segment_dist2(px, py, segs[s, 0], segs[s, 1], segs[s, 2], segs[s, 3]) > reach * reach:
                    continue
                for k in range(8):
                    ux = ray_x[k]
                    uy = ray_y[k]
                    d = _ray_segment(
                        px + R * ux, py + R * uy, ux, uy, PROX_RANGE, segs[s, 0], segs[s, 1], segs[s, 2], segs[s, 3]
                    )
                    hit[k] = min(hit[k], d)
            # --- neighbours: proximity to robots and range-and-bearing --------------------
            n_heard = 0
            vx = 0.0
            vy = 0.0
            ci = cell_of[i]
            cxi = ci % nc
            cyi = ci // nc
            for gy in range(max(0, cyi - 1), min(nc, cyi + 2)):
                for gx in range(max(0, cxi - 1), min(nc, cxi + 2)):
                    c = gy * nc + gx
                    for q in range(start[c], start[c + 1]):
                        j = order[q]
                        if j == i:
                            continue
                        dx = pos[b, j, 0] - px
                        dy = pos[b, j, 1] - py
                        d2 = dx * dx + dy * dy
                        if d2 >= RAB_RANGE * RAB_RANGE:
                            continue
                        dist = math.sqrt(d2)
                        if dist < reach + R:
                            for k in range(8):
                                ux = ray_x[k]
                                uy = ray_y[k]
                                fx = px + R * ux - pos[b, j, 0]
                                fy = py + R * uy - pos[b, j, 1]
                                bb = fx * ux + fy * uy
                                cc = fx * fx + fy * fy - R * R
                                if cc <= 0.0:
                                    hit[k] = 0.0  # ray starts inside a touching robot
                                    continue
                                disc = bb * bb - cc
                                if disc >= 0.0:
                                    tt = -bb - math.sqrt(disc)
                                    if 0.0 <= tt <= PROX_RANGE and tt < hit[k]:
                                        hit[k] = tt
                        if _u01(key ^ _SALT_RAB, (t * N + i) * N + j) < loss:
                            continue
                        n_heard += 1
                        range_cm = max(0.0, 100.0 * dist - 7.0)
                        inv = 1.0 / ((1.0 + range_cm) * max(dist, 1e-9))
                        # bearing in the receiver's frame
                        vx += (dx * ch + dy * sh) * inv
                        vy += (-dx * sh + dy * ch) * inv
            for k in range(8):
                v = _prox_value(hit[k]) if hit[k] < np.inf else 0.0
                v += noise * (2.0 * _u01(key, base_c + _CH_PROX + k) - 1.0)
                obs[b, i, k] = min(1.0, max(0.0, v))
            # --- light ----------------------------------------------------------------------
            base = 0.0
            phi = 0.0
            if lon:
                ddx = lx - px
                ddy = ly - py
                ddz = lz - SENSOR_HEIGHT
                r = math.sqrt(ddx * ddx + ddy * ddy + ddz * ddz) / lint
                if r <= 2.5:
                    base = math.exp(-2.0 * r)
                    for s in range(S):
                        f = _segments_cross(px, py, lx, ly, segs[s, 0], segs[s, 1], segs[s, 2], segs[s, 3])
                        if f >= 0.0 and SENSOR_HEIGHT + ddz * f < seg_h[s]:
                            base = 0.0
                            break
                phi = math.atan2(ddy, ddx) - h
            for k in range(8):
                v = 0.0
                if base > 0.0:
                    th = abs((phi - rep[k] + math.pi) % (2.0 * math.pi) - math.pi)
                    v = base * max(0.0, 1.0 - 2.0 * th / math.pi)
                v += noise * (2.0 * _u01(key, base_c + _CH_LIGHT + k) - 1.0)
                obs[b, i, 8 + k] = min(1.0, max(0.0, v))
            # --- ground: three sensors, then the 5-step window ---------------------------
            n_black = 0
            n_white = 0
            for k in range(3):
                gx_ = px + GROUND_OFFSETS[k, 0] * ch - GROUND_OFFSETS[k, 1] * sh
                gy_ = py + GROUND_OFFSETS[k, 0] * sh + GROUND_OFFSETS[k, 1] * ch
                g = floor_at(gx_, gy_, kinds, params, colors)
                g += noise * (2.0 * _u01(key, base_c + _CH_GROUND + k) - 1.0)
                g = min(1.0, max(0.0, g))
                if t == 0:  # a new run: the window starts full of the first reading
                    for w in range(GROUND_WINDOW):
                        ground_win[b, i, w, k] = g
                ground_win[b, i, wslot, k] = g
            for w in range(GROUND_WINDOW):
                for k in range(3):
                    if ground_win[b, i, w, k] < 0.03:
                        n_black += 1
                    elif ground_win[b, i, w, k] > 0.85:
                        n_white += 1
            cls = 0.0 if n_black > 10 else (1.0 if n_white > 10 else 0.5)
            obs[b, i, 16] = cls
            obs[b, i, 17] = cls
            obs[b, i, 18] = cls
            # --- reference model: n and the attraction vector over the message buffer -----
            if t == 0:
                for w in range(RAB_BUFFER):
                    rab_ring[b, i, w, 0] = 0.0
                    rab_ring[b, i, w, 1] = 0.0
            rab_ring[b, i, slot, 0] = vx
            rab_ring[b, i, slot, 1] = vy
            ax = 0.0
            ay = 0.0
            for w in range(RAB_BUFFER):
                ax += rab_ring[b, i, w, 0]
                ay += rab_ring[b, i, w, 1]
            obs[b, i, 19] = n_heard
            obs[b, i, 20] = ax
            obs[b, i, 21] = ay
            # --- objective support: robots on each patch ---------------------------------
            for p in range(P):
                dx = px - params[p, 0]
                dy = py - params[p, 1]
                if kinds[p] == 0:
                    if dx * dx + dy * dy <= params[p, 2] * params[p, 2]:
                        patch_counts[b, p] += 1
                else:
                    qx = dx * params[p, 4] + dy * params[p, 5]
                    qy = -dx * params[p, 5] + dy * params[p, 4]
                    if abs(qx) <= params[p, 2] and abs(qy) <= params[p, 3]:
                        patch_counts[b, p] += 1
