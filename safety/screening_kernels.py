"""The per-triple loops of the screening, compiled with numba.

A tick screens 10^5 to 10^6 (candidate, agent mode, interval) triples and keeps a few thousand. In
numpy each of the screening's tests runs as a dozen array passes over every triple that reached it,
and the gathers of those passes cost more than the arithmetic; here each triple is tested once, in
order, and dropped at the first test that separates it. The tests are the ones `screening` describes,
written with the same expressions in the same order as the numpy formulation they replaced, whose
verdicts, first contacts and clearances they reproduce bit for bit (docs/benchmarks.md; the tests
check them against shapely and FCL).

`cache=True` keeps the compiled code beside this file, so only the first process after an install
pays the compilation (about 20 s); the safety layer calls `warm_up` when it is built, so that no
tick does.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

_CACHE = True


@njit(cache=_CACHE)
def _lateral_separation(dx, dy, ca, sa, wa, lb, wb, cb, sb):
    c = abs(ca * cb + sa * sb)
    s = abs(sa * cb - ca * sb)
    return abs(-dx * sa + dy * ca) - (wa + lb * s + wb * c)


@njit(cache=_CACHE)
def separation(dx, dy, ca, sa, la, wa, cb, sb, lb, wb):
    """geometry.separation_of_offset of one pair: the separating-axis gap, B's centre offset (dx, dy)
    from A's, headings as cosine and sine, half sizes."""
    c = abs(ca * cb + sa * sb)  # |cos(b - a)|
    s = abs(sa * cb - ca * sb)  # |sin(b - a)|
    gap = abs(dx * ca + dy * sa) - (la + lb * c + wb * s)
    gap = max(gap, _lateral_separation(dx, dy, ca, sa, wa, lb, wb, cb, sb))
    gap = max(gap, abs(dx * cb + dy * sb) - (lb + la * c + wa * s))
    return max(gap, abs(-dx * sb + dy * cb) - (wb + la * s + wa * c))


_SIGN_X = (1.0, -1.0, -1.0, 1.0)
_SIGN_Y = (1.0, 1.0, -1.0, -1.0)


@njit(cache=_CACHE)
def _corners_to_box(x, y, c, s, half_length, half_width, xq, yq, cq, sq, half_length_q, half_width_q):
    cos_rel, sin_rel = c * cq + s * sq, s * cq - c * sq
    dx, dy = x - xq, y - yq
    centre_along, centre_across = dx * cq + dy * sq, dy * cq - dx * sq
    least = np.inf
    for j in range(4):
        corner_x, corner_y = _SIGN_X[j] * half_length, _SIGN_Y[j] * half_width
        along = cos_rel * corner_x - sin_rel * corner_y + centre_along
        across = sin_rel * corner_x + cos_rel * corner_y + centre_across
        out_l = max(abs(along) - half_length_q, 0.0)
        out_w = max(abs(across) - half_width_q, 0.0)
        least = min(least, math.sqrt(out_l * out_l + out_w * out_w))
    return least


@njit(cache=_CACHE)
def distance(xa, ya, ca, sa, la, wa, xb, yb, cb, sb, lb, wb):
    """The exact distance of one pair of boxes (half sizes, headings as cosine and sine): 0 where the
    separating-axis test finds no gap, else the least distance from a corner of either box to the
    other."""
    if separation(xb - xa, yb - ya, ca, sa, la, wa, cb, sb, lb, wb) <= 0.0:
        return 0.0
    return min(_corners_to_box(xa, ya, ca, sa, la, wa, xb, yb, cb, sb, lb, wb),
               _corners_to_box(xb, yb, cb, sb, lb, wb, xa, ya, ca, sa, la, wa))


@njit(cache=_CACHE)
def _distances(xa, ya, ca, sa, la, wa, xb, yb, cb, sb, lb, wb):
    out = np.empty(xa.shape[0])
    for i in range(xa.shape[0]):
        out[i] = distance(xa[i], ya[i], ca[i], sa[i], la[i], wa[i], xb[i], yb[i], cb[i], sb[i], lb[i], wb[i])
    return out


def distances(*columns):
    """distance over P pairs, each argument (P,)."""
    return _distances(*(_floats(c) for c in columns))


@njit(cache=_CACHE)
def _interval_bounds(xy, yaw, cos, sin, half_length, half_width, group_start, group_count):
    rows, steps = xy.shape[0], xy.shape[1] - 1
    bounds = np.empty((steps, rows, 4))
    for r in range(rows):
        hl, hw = half_length[r], half_width[r]
        radius = math.hypot(hl, hw)
        for k in range(steps):
            c0, s0, c1, s1 = abs(cos[r, k]), abs(sin[r, k]), abs(cos[r, k + 1]), abs(sin[r, k + 1])
            turn = radius * 0.5 * abs(yaw[r, k + 1] - yaw[r, k])
            half_x = max(hl * c0 + hw * s0, hl * c1 + hw * s1) + turn
            half_y = max(hl * s0 + hw * c0, hl * s1 + hw * c1) + turn
            x0, y0, x1, y1 = xy[r, k, 0], xy[r, k, 1], xy[r, k + 1, 0], xy[r, k + 1, 1]
            bounds[k, r, 0], bounds[k, r, 1] = min(x0, x1) - half_x, min(y0, y1) - half_y
            bounds[k, r, 2], bounds[k, r, 3] = max(x0, x1) + half_x, max(y0, y1) + half_y
    groups = group_start.shape[0]
    together = np.empty((steps, groups, 4))
    for g in range(groups):
        first = group_start[g]
        for k in range(steps):
            for j in range(4):
                together[k, g, j] = bounds[k, first, j]
            for r in range(first + 1, first + group_count[g]):
                together[k, g, 0] = min(together[k, g, 0], bounds[k, r, 0])
                together[k, g, 1] = min(together[k, g, 1], bounds[k, r, 1])
                together[k, g, 2] = max(together[k, g, 2], bounds[k, r, 2])
                together[k, g, 3] = max(together[k, g, 3], bounds[k, r, 3])
    return bounds, together


def interval_bounds(xy, yaw, cos, sin, half_length, half_width, group_start=None, group_count=None):
    """(bounds (S, R, 4), together (S, G, 4)): screening.swept_bounds of R boxes (centres xy
    (R, S+1, 2), headings yaw (R, S+1) with their cosines and sines, half sizes (R,)) as x low,
    y low, x high, y high, interval first, and the bounds that hold each group of rows (group_start,
    group_count; none without them) together."""
    if group_start is None:
        group_start = group_count = np.zeros(0, np.int64)
    return _interval_bounds(_floats(xy), _floats(yaw), _floats(cos), _floats(sin), _floats(half_length),
                            _floats(half_width), _ints(group_start), _ints(group_count))


@njit(cache=_CACHE)
def _pair_triples(ego_bounds, track_bounds, group_start, group_count, group_bounds,
                  ex, ey, eyaw, ec, es, tx, ty, tyaw, tc, ts, half_ego_length, half_ego_width, half_length,
                  half_width, reach, slack, near_c, near_t, near_k, gaps, touch, end_separation):
    """Stages 1 and 2 of the screening over every (candidate c, track t, interval k), in the order
    c, k, t (tracks come agent by agent).

    ego_bounds (S, N, 4), track_bounds (S, M, 4), group_bounds (S, G, 4): the swept bounds (x low,
    y low, x high, y high) of the candidates, the tracks and each agent's tracks together, interval
    first so that the loops below read them in order; group_start, group_count: each agent's first
    track and its number of tracks; ex .. ts: the poses as flat columns (row c * (S + 1) + k), with
    their cosines and sines; half sizes; reach: the distance within which a pair is kept for the
    clearance; slack: SAT_SLACK_M.

    Fills near_c, near_t, near_k (P,): the (c, t, k) whose swept boxes' gap is under reach, with
    that gap in gaps (P,); touch (Q,): the rows of those whose interval gap is within slack (they go
    on to the swept separating-axis test), with the separating-axis gap at their interval's end
    sample in end_separation (Q,). Returns (P, Q), which go on counting past the buffers' ends (the
    caller then runs it again with larger ones): a buffer grown inside a compiled loop costs a
    reference count on every access, twenty times the work here.
    """
    steps, n = ego_bounds.shape[0], ego_bounds.shape[1]
    groups = group_start.shape[0]
    s1 = steps + 1
    # the agents whose bounds meet the box around all candidates of an interval, grown by the reach:
    # most (interval, agent) pairs are dropped here once, not once per candidate
    live = np.empty((steps, groups), np.int64)
    live_count = np.zeros(steps, np.int64)
    for k in range(steps):
        lo_x, lo_y, hi_x, hi_y = np.inf, np.inf, -np.inf, -np.inf
        for c in range(n):
            lo_x = min(lo_x, ego_bounds[k, c, 0] - reach)
            lo_y = min(lo_y, ego_bounds[k, c, 1] - reach)
            hi_x = max(hi_x, ego_bounds[k, c, 2] + reach)
            hi_y = max(hi_y, ego_bounds[k, c, 3] + reach)
        for g in range(groups):
            if (lo_x <= group_bounds[k, g, 2] and group_bounds[k, g, 0] <= hi_x
                    and lo_y <= group_bounds[k, g, 3] and group_bounds[k, g, 1] <= hi_y):
                live[k, live_count[k]] = g
                live_count[k] += 1
    room, touch_room = near_c.shape[0], touch.shape[0]
    used = 0
    touched = 0
    ego_r = math.hypot(half_ego_length, half_ego_width)
    for c in range(n):
        for k in range(steps):
            e_lo_x, e_lo_y, e_hi_x, e_hi_y = ego_bounds[k, c, 0], ego_bounds[k, c, 1], ego_bounds[k, c, 2], ego_bounds[k, c, 3]
            for j in range(live_count[k]):
                g = live[k, j]
                if not (e_lo_x - reach <= group_bounds[k, g, 2] and group_bounds[k, g, 0] <= e_hi_x + reach
                        and e_lo_y - reach <= group_bounds[k, g, 3] and group_bounds[k, g, 1] <= e_hi_y + reach):
                    continue
                for t in range(group_start[g], group_start[g] + group_count[g]):
                    gap = max(max(track_bounds[k, t, 0] - e_hi_x, e_lo_x - track_bounds[k, t, 2]),
                              max(track_bounds[k, t, 1] - e_hi_y, e_lo_y - track_bounds[k, t, 3]))
                    if not gap < reach:
                        continue
                    if used < room:
                        near_c[used], near_t[used], near_k[used] = c, t, k
                        gaps[used] = gap
                    used += 1
                    if not gap <= slack:
                        continue
                    # the interval gap, a lower bound of the boxes' distance over the interval: the
                    # separating-axis gap at either end, less the relative displacement of the centres
                    # and the most a corner moves by turning (R |dyaw| for each box); between the ends
                    # every relative pose lies within those distances of both end poses. It is exact
                    # for boxes side by side, so a car in the next lane is told apart from one in the
                    # way. The ego's lateral axis alone first: a lower bound too, it separates most
                    # such pairs, and the four axes run on the rest
                    e0, t0 = c * s1 + k, t * s1 + k
                    e1, t1 = e0 + 1, t0 + 1
                    moved = math.hypot((tx[t1] - tx[t0]) - (ex[e1] - ex[e0]), (ty[t1] - ty[t0]) - (ey[e1] - ey[e0]))
                    turned = (ego_r * abs(eyaw[e1] - eyaw[e0])
                              + math.hypot(half_length[t], half_width[t]) * abs(tyaw[t1] - tyaw[t0]))
                    loss = moved + turned
                    lateral = max(_lateral_separation(tx[t0] - ex[e0], ty[t0] - ey[e0], ec[e0], es[e0], half_ego_width,
                                                      half_length[t], half_width[t], tc[t0], ts[t0]),
                                  _lateral_separation(tx[t1] - ex[e1], ty[t1] - ey[e1], ec[e1], es[e1], half_ego_width,
                                                      half_length[t], half_width[t], tc[t1], ts[t1])) - loss
                    if not lateral <= slack:
                        continue
                    at_end = separation(tx[t1] - ex[e1], ty[t1] - ey[e1], ec[e1], es[e1], half_ego_length,
                                        half_ego_width, tc[t1], ts[t1], half_length[t], half_width[t])
                    at_start = separation(tx[t0] - ex[e0], ty[t0] - ey[e0], ec[e0], es[e0], half_ego_length,
                                          half_ego_width, tc[t0], ts[t0], half_length[t], half_width[t])
                    if not max(at_start, at_end) - loss <= slack:
                        continue
                    if touched < touch_room:
                        touch[touched] = used - 1
                        end_separation[touched] = at_end
                    touched += 1
    return used, touched


class _Buffers:
    """pair_triples' output buffers, sized by the largest call so far (never shrunk: the next tick
    meets much the same traffic), so that a tick allocates them once and runs the loop once."""

    near = 1 << 15
    touch = 1 << 12


def pair_triples(ego_bounds, track_bounds, group_start, group_count, group_bounds, ex, ey, eyaw, ec, es, tx, ty,
                 tyaw, tc, ts, half_ego_length, half_ego_width, half_length, half_width, reach, slack):
    """_pair_triples with buffers of the right size: (near_c, near_t, near_k, gap, touch,
    end_separation), each cut to its length."""
    ego_bounds, track_bounds, group_bounds, ex, ey, eyaw, ec, es, tx, ty, tyaw, tc, ts, half_length, half_width = (
        _floats(v) for v in (ego_bounds, track_bounds, group_bounds, ex, ey, eyaw, ec, es, tx, ty, tyaw, tc, ts,
                             half_length, half_width))
    group_start, group_count = _ints(group_start), _ints(group_count)
    half_ego_length, half_ego_width, reach, slack = float(half_ego_length), float(half_ego_width), float(reach), float(slack)
    while True:
        near = [np.empty(_Buffers.near, np.int64) for _ in range(3)] + [np.empty(_Buffers.near)]
        touch = [np.empty(_Buffers.touch, np.int64), np.empty(_Buffers.touch)]
        used, touched = _pair_triples(ego_bounds, track_bounds, group_start, group_count, group_bounds, ex, ey, eyaw,
                                      ec, es, tx, ty, tyaw, tc, ts, half_ego_length, half_ego_width, half_length,
                                      half_width, reach, slack, *near, *touch)
        if used <= _Buffers.near and touched <= _Buffers.touch:
            return tuple(b[:used] for b in near) + tuple(b[:touched] for b in touch)
        _Buffers.near, _Buffers.touch = max(_Buffers.near, 2 * used), max(_Buffers.touch, 2 * touched)


@njit(cache=_CACHE)
def _clearances(near_c, near_t, near_k, gaps, excluded, ex, ey, ec, es, tx, ty, tc, ts, half_ego_length, half_ego_width, half_length,
               half_width, s1, n):
    """(n,) each candidate's least exact box distance over its near (c, t, k) rows (pair_triples),
    at each row's interval-end sample k + 1; inf for a candidate with none or `excluded` (colliding).
    Branch and bound on lower bounds only, so the least distance is exact: the row with the least
    swept gap gives a first upper bound, and a row is measured only where its swept gap and then its
    separating-axis gap are under the best so far."""
    best = np.full(n, np.inf)
    rows = near_c.shape[0]
    a = 0
    while a < rows:
        c = near_c[a]
        b = a
        least = a
        while b < rows and near_c[b] == c:
            if gaps[b] < gaps[least]:
                least = b
            b += 1
        if not excluded[c]:
            upper = np.inf
            for j in range(-1, b - a):
                r = least if j < 0 else a + j
                if j >= 0 and (r == least or not gaps[r] < upper):
                    continue
                e, t = c * s1 + near_k[r] + 1, near_t[r] * s1 + near_k[r] + 1
                tr = near_t[r]
                if j >= 0:
                    bound = max(separation(tx[t] - ex[e], ty[t] - ey[e], ec[e], es[e], half_ego_length, half_ego_width,
                                           tc[t], ts[t], half_length[tr], half_width[tr]), 0.0)
                    if not bound < upper:
                        continue
                upper = min(upper, distance(ex[e], ey[e], ec[e], es[e], half_ego_length, half_ego_width,
                                            tx[t], ty[t], tc[t], ts[t], half_length[tr], half_width[tr]))
            best[c] = upper
        a = b
    return best


@njit(cache=_CACHE)
def _turn_growth(length, width, yaw0, yaw1):
    """R |yaw1 - yaw0| / 2 [m], R the box's half diagonal: how far a corner strays from the box at
    the middle heading while the box turns from yaw0 to yaw1."""
    return 0.25 * math.hypot(length, width) * abs(yaw1 - yaw0)


@njit(cache=_CACHE)
def _swept_overlap(a0x, a0y, a1x, a1y, ya0, ya1, length_a, width_a, b0x, b0y, b1x, b1y, yb0, yb1, length_b, width_b,
                   slack):
    """Stage 3 for one pair: (first, last), the fractions of the motion between which boxes A and B,
    each moving linearly from pose 0 to pose 1, overlap (first > last where they never do). Each
    box is taken at its middle heading, grown by its half diagonal times half its turn, which covers
    it at every heading in between (exact for a translation); on each of the four box axes the
    projections overlap during one sub-interval of time, and the boxes overlap exactly where the four
    sub-intervals meet."""
    grow_a = _turn_growth(length_a, width_a, ya0, ya1)
    grow_b = _turn_growth(length_b, width_b, yb0, yb1)
    la, wa = 0.5 * length_a + grow_a, 0.5 * width_a + grow_a
    lb, wb = 0.5 * length_b + grow_b, 0.5 * width_b + grow_b
    mid_a, mid_b = 0.5 * (ya0 + ya1), 0.5 * (yb0 + yb1)
    ca, sa, cb, sb = math.cos(mid_a), math.sin(mid_a), math.cos(mid_b), math.sin(mid_b)
    c, s = abs(ca * cb + sa * sb), abs(sa * cb - ca * sb)
    px, py = b0x - a0x, b0y - a0y
    dx, dy = (b1x - a1x) - px, (b1y - a1y) - py
    first, last = 0.0, 1.0
    for axis in range(4):
        if axis == 0:
            nx, ny, reach = ca, sa, la + lb * c + wb * s
        elif axis == 1:
            nx, ny, reach = -sa, ca, wa + lb * s + wb * c
        elif axis == 2:
            nx, ny, reach = cb, sb, lb + la * c + wa * s
        else:
            nx, ny, reach = -sb, cb, wb + la * s + wa * c
        reach = reach + slack
        c0, c1 = px * nx + py * ny, dx * nx + dy * ny
        if abs(c1) > 1e-12:
            t_in, t_out = (-reach - c0) / c1, (reach - c0) / c1
            low, high = min(t_in, t_out), max(t_in, t_out)
        elif abs(c0) > reach:
            low, high = np.inf, -np.inf
        else:
            low, high = -np.inf, np.inf
        first, last = max(first, low), min(last, high)
    return first, last


@njit(cache=_CACHE)
def _swept_overlaps(a0, a1, ya0, ya1, length_a, width_a, b0, b1, yb0, yb1, length_b, width_b, slack):
    p = a0.shape[0]
    first, last = np.empty(p), np.empty(p)
    for i in range(p):
        first[i], last[i] = _swept_overlap(a0[i, 0], a0[i, 1], a1[i, 0], a1[i, 1], ya0[i], ya1[i], length_a[i],
                                           width_a[i], b0[i, 0], b0[i, 1], b1[i, 0], b1[i, 1], yb0[i], yb1[i],
                                           length_b[i], width_b[i], slack)
    return first, last


def swept_overlap(a0, a1, ya0, ya1, length_a, width_a, b0, b1, yb0, yb1, length_b, width_b, slack):
    """_swept_overlap over P pairs (centres (P, 2), the rest (P,)): (first, last), each (P,)."""
    return _swept_overlaps(*(_floats(v) for v in (a0, a1, ya0, ya1, length_a, width_a, b0, b1, yb0, yb1, length_b,
                                                   width_b)), float(slack))


@njit(cache=_CACHE)
def _swept_hits(ci, ti, ki, end_separation, ex, ey, eyaw, tx, ty, tyaw, ego_length, ego_width, length, width, s1, dt,
               tracks, slack, tolerance):
    """Stage 3 (screening._collisions) on the triples that stages 1-2 kept, in their order
    (candidate by candidate): each (candidate c, track t) that overlaps at a sample (end_separation
    within slack) is swept only up to its first such sample; each interval is cut into parts whose
    turn grows a box by under `tolerance`, and the swept separating-axis test gives each (c, t) its
    first contact.

    Returns (c, t, when, ego_box, agent_box) over the (c, t) that touch, candidate by candidate in
    time order (ties by track): when [s] the first contact, and both boxes (x, y, yaw, length,
    width) at the middle of that part's overlap, each at its middle heading grown by its turn, as
    FCL is to confirm them."""
    rows = ci.shape[0]
    out_c = np.empty(rows, np.int64)
    out_t = np.empty(rows, np.int64)
    out_when = np.empty(rows)
    ego_box = np.empty((rows, 5))
    agent_box = np.empty((rows, 5))
    first_end = np.full(tracks, np.iinfo(np.int64).max)
    best_when = np.full(tracks, np.inf)
    best_box = np.empty((tracks, 10))
    seen = np.empty(rows, np.int64)
    ego_r = 0.5 * math.hypot(ego_length, ego_width)
    written = 0
    a = 0
    while a < rows:
        c = ci[a]
        b = a
        while b < rows and ci[b] == c:
            if end_separation[b] <= slack:
                first_end[ti[b]] = min(first_end[ti[b]], ki[b] + 1)
            b += 1
        hit_tracks = 0
        for r in range(a, b):
            t, k = ti[r], ki[r]
            if not k + 1 <= first_end[t]:
                continue
            e0, t0 = c * s1 + k, t * s1 + k
            e1, t1 = e0 + 1, t0 + 1
            agent_r = 0.5 * math.hypot(length[t], width[t])
            turn = max(ego_r * abs(eyaw[e1] - eyaw[e0]), agent_r * abs(tyaw[t1] - tyaw[t0])) / 2
            parts = max(math.ceil(turn / tolerance), 1.0)
            count = int(parts)
            for index in range(count):
                f0, f1 = index / count, (index + 1) / count
                a0x, a0y = ex[e0] + (ex[e1] - ex[e0]) * f0, ey[e0] + (ey[e1] - ey[e0]) * f0
                a1x, a1y = ex[e0] + (ex[e1] - ex[e0]) * f1, ey[e0] + (ey[e1] - ey[e0]) * f1
                ya0, ya1 = eyaw[e0] + (eyaw[e1] - eyaw[e0]) * f0, eyaw[e0] + (eyaw[e1] - eyaw[e0]) * f1
                b0x, b0y = tx[t0] + (tx[t1] - tx[t0]) * f0, ty[t0] + (ty[t1] - ty[t0]) * f0
                b1x, b1y = tx[t0] + (tx[t1] - tx[t0]) * f1, ty[t0] + (ty[t1] - ty[t0]) * f1
                yb0, yb1 = tyaw[t0] + (tyaw[t1] - tyaw[t0]) * f0, tyaw[t0] + (tyaw[t1] - tyaw[t0]) * f1
                enter, leave = _swept_overlap(a0x, a0y, a1x, a1y, ya0, ya1, ego_length, ego_width, b0x, b0y, b1x, b1y,
                                              yb0, yb1, length[t], width[t], slack)
                if not enter <= leave:
                    continue
                when = (k + f0 + (f1 - f0) * max(enter, 0.0)) * dt
                if best_when[t] == np.inf:
                    seen[hit_tracks] = t
                    hit_tracks += 1
                elif not when < best_when[t]:
                    continue
                best_when[t] = when
                middle = 0.5 * (max(enter, 0.0) + min(leave, 1.0))
                grow_a = _turn_growth(ego_length, ego_width, ya0, ya1)
                grow_b = _turn_growth(length[t], width[t], yb0, yb1)
                box = best_box[t]
                box[0], box[1] = a0x + (a1x - a0x) * middle, a0y + (a1y - a0y) * middle
                box[2], box[3], box[4] = 0.5 * (ya0 + ya1), ego_length + 2 * grow_a, ego_width + 2 * grow_a
                box[5], box[6] = b0x + (b1x - b0x) * middle, b0y + (b1y - b0y) * middle
                box[7], box[8], box[9] = 0.5 * (yb0 + yb1), length[t] + 2 * grow_b, width[t] + 2 * grow_b
        # this candidate's touching tracks in time order, ties by track
        touched = np.sort(seen[:hit_tracks])
        order = np.argsort(best_when[touched], kind="mergesort")
        for j in range(hit_tracks):
            t = touched[order[j]]
            out_c[written], out_t[written], out_when[written] = c, t, best_when[t]
            ego_box[written] = best_box[t, :5]
            agent_box[written] = best_box[t, 5:]
            written += 1
        for r in range(a, b):
            first_end[ti[r]] = np.iinfo(np.int64).max
            best_when[ti[r]] = np.inf
        a = b
    return out_c[:written], out_t[:written], out_when[:written], ego_box[:written], agent_box[:written]


def clearances(near_c, near_t, near_k, gaps, excluded, ex, ey, ec, es, tx, ty, tc, ts, half_ego_length, half_ego_width,
               half_length, half_width, s1, n):
    """_clearances on its arguments as the compiled code takes them."""
    return _clearances(_ints(near_c), _ints(near_t), _ints(near_k), _floats(gaps), np.ascontiguousarray(excluded, np.bool_),
                       *(_floats(v) for v in (ex, ey, ec, es, tx, ty, tc, ts)), float(half_ego_length),
                       float(half_ego_width), _floats(half_length), _floats(half_width), int(s1), int(n))


def swept_hits(ci, ti, ki, end_separation, ex, ey, eyaw, tx, ty, tyaw, ego_length, ego_width, length, width, s1, dt,
               tracks, slack, tolerance):
    """_swept_hits on its arguments as the compiled code takes them."""
    return _swept_hits(_ints(ci), _ints(ti), _ints(ki), *(_floats(v) for v in (end_separation, ex, ey, eyaw, tx, ty, tyaw)),
                       float(ego_length), float(ego_width), _floats(length), _floats(width), int(s1), float(dt),
                       int(tracks), float(slack), float(tolerance))


def _floats(values) -> np.ndarray:
    """values as a C-ordered float64 array (a view where they are one already): the compiled code is
    built for that layout alone, and another would be compiled anew, for seconds, inside a tick."""
    return np.ascontiguousarray(values, np.float64)


def _ints(values) -> np.ndarray:
    return np.ascontiguousarray(values, np.int64)


def warm_up() -> None:
    """Compile (or load from the cache) every kernel, on a one-candidate, one-track scene."""
    distances(*([np.zeros(1)] * 12))
    interval_bounds(np.zeros((1, 2, 2)), np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 2)), np.ones(1), np.ones(1),
                    np.zeros(1, np.int64), np.ones(1, np.int64))
    bounds = np.array([[[0.0, 0.0, 1.0, 1.0]]])
    zeros, ones, index = np.zeros(2), np.ones(2), np.zeros(1, np.int64)
    near_c, near_t, near_k, gaps, _, _ = pair_triples(bounds, bounds, index, index + 1, bounds, zeros, zeros, zeros, ones,
                                                      zeros, zeros, zeros, zeros, ones, zeros, 1.0, 1.0, ones[:1],
                                                      ones[:1], 2.0, 1e-3)
    clearances(near_c, near_t, near_k, gaps, np.zeros(1, np.bool_), zeros, zeros, ones, zeros, zeros, zeros, ones, zeros,
               1.0, 1.0, ones[:1], ones[:1], 2, 1)
    swept_hits(index, index, index, np.zeros(1), zeros, zeros, zeros, zeros, zeros, zeros, 1.0, 1.0, ones[:1], ones[:1],
               2, 0.1, 1, 1e-3, 0.05)
    swept_overlap(np.zeros((1, 2)), np.ones((1, 2)), *([np.zeros(1)] * 2 + [np.ones(1)] * 2), np.zeros((1, 2)),
                  np.ones((1, 2)), *([np.zeros(1)] * 2 + [np.ones(1)] * 2), 0.0)
