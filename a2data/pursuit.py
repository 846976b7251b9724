"""Compiled pure pursuit along a path (numba): the arc-length queries of
:class:`~a2data.paths.Polyline` and the step loop of the expert follower
(:func:`a2data.expert.follow_path`, which documents the rules).

As in :mod:`a2data.lineofsight` (whose tests and motion step these loops call), the
arithmetic is the numpy / Python float arithmetic it replaced, operation for operation,
so every decision is the same to the bit. The aim heading is libm's ``atan2``, not
numpy's ``arctan2`` (AVX-512 builds round the last bit of ~7 % of results the other way):
where that bit could decide a turn, :func:`_aim_error` asks numpy's own. Imported lazily,
like :mod:`a2data.lineofsight`.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, types

from .agent import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, yaw_from_direction
from .lineofsight import B1, F8, FIELD, I8, VECTOR, bisect_left, forward_xz, hypot, sample_count, sample_fractions, trace
from .segmenttrace import BLOCKED

#: :func:`follow` outcomes: the actions end in STOP; the follower gives up (too many
#: steps, the goal heading out of reach); the caller is to re-plan from the last pose.
STOPPED, GAVE_UP, REPLAN = 0, 1, 2

PATH = types.Array(F8, 2, "C", readonly=True)
"""(k, 2) float64 x-z path points, contiguous."""
_ARC = (VECTOR, VECTOR, PATH)  # arc lengths (k,), segment lengths (k − 1,), points (k, 2)

_TWO_PI = 2 * math.pi


@njit(cache=True)
def _bisect_right(values, x):
    """``bisect.bisect_right(values, x)`` on a sorted array."""
    lo, hi = 0, len(values)
    while lo < hi:
        mid = (lo + hi) // 2
        if x < values[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(types.Tuple((F8, F8, I8))(*_ARC, F8), cache=True)
def point_at(arc, lengths, points, s):
    """Point ``(x, z)`` at arc length ``s`` (clamped to the path) and the index of its segment
    (:meth:`Polyline.at`)."""
    # conditional expressions clamp like min/max
    last = len(lengths) - 1
    s = 0.0 if s < 0.0 else arc[-1] if s > arc[-1] else s
    i = _bisect_right(arc, s) - 1
    i = 0 if i < 0 else last if i > last else i
    t = (s - arc[i]) / lengths[i] if lengths[i] > 0 else 0.0
    t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
    return points[i, 0] + t * (points[i + 1, 0] - points[i, 0]), points[i, 1] + t * (points[i + 1, 1] - points[i, 1]), i


@njit(cache=True)
def project(arc, lengths, points, x, z, s_from, window):
    """Arc length in ``[s_from, s_from + window]`` of the path point closest to ``(x, z)``, and
    its distance (m); the first segment wins a tie (:meth:`Polyline.project`)."""
    end = arc[-1]
    s_to = s_from + window
    s_to = end if s_to > end else s_to
    best_s, best_d = s_from, math.inf
    # segments ending before s_from are skipped, and the loop stops past s_to
    first = bisect_left(arc, s_from, 0) - 1
    for i in range(first if first > 0 else 0, len(lengths)):
        a0 = arc[i]
        if a0 > s_to:
            break
        if arc[i + 1] < s_from:
            continue
        length = lengths[i]
        dx, dz = points[i + 1, 0] - points[i, 0], points[i + 1, 1] - points[i, 1]
        t = ((x - points[i, 0]) * dx + (z - points[i, 1]) * dz) / (length * length) if length > 0 else 0.0
        t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
        s = a0 + t * length
        s = s_from if s < s_from else s_to if s > s_to else s
        px, pz, _ = point_at(arc, lengths, points, s)
        d = hypot(x - px, z - pz)
        if d < best_d:
            best_s, best_d = s, d
    return best_s, best_d


@njit(cache=True)
def _wrap(angle):
    """:func:`a2data.agent.wrap_angle` of one float, to the bit: numba's float ``%`` is numpy's
    ``mod`` (fmod, then the divisor added when the signs differ, a zero taking the
    divisor's sign)."""
    return math.pi - (math.pi - angle) % _TWO_PI


@njit(cache=True)
def _yaw_towards(dx, dz):
    """:func:`a2data.agent.yaw_from_direction` of one direction, numpy's own ``arctan2``."""
    with numba.objmode(yaw="float64"):
        yaw = float(yaw_from_direction(dx, dz))
    return yaw


AIM_BAND = 1e-9
"""Half-width (rad) of the bands around the turn decision's thresholds (half a turn, π)
inside which the aim heading is recomputed with numpy's ``arctan2`` (:func:`_aim_error`);
far above the last-bit difference between libm's and numpy's results."""


@njit(cache=True)
def _aim_error(aim_yaw, exact, dx, dz, yaw, half_turn):
    """``wrap(aim_yaw − yaw)`` → (error, aim yaw, exact).

    The aim heading comes from libm's ``atan2``; numpy's ``arctan2``, which
    :func:`a2data.agent.yaw_from_direction` calls, rounds the last bit of some results the
    other way (AVX-512 builds). Only two decisions read the error: turn when it exceeds
    half a turn, to the side of its sign (which flips at ±π). Away from those thresholds a
    last-bit difference changes neither; within :data:`AIM_BAND` of one the heading of the
    direction ``(dx, dz)`` is recomputed with numpy's own function (and kept: ``exact``), so
    every decision is numpy's."""
    error = _wrap(aim_yaw - yaw)
    if not exact and (abs(abs(error) - half_turn) < AIM_BAND or math.pi - abs(error) < AIM_BAND):
        aim_yaw, exact = _yaw_towards(dx, dz), True
        error = _wrap(aim_yaw - yaw)
    return error, aim_yaw, exact


_STEP_ARGS = (FIELD, FIELD, F8, F8, F8)  # the clearance field in cells, origin, resolution


@njit(cache=True)
def _goal_action(yaw, goal_yaw, has_goal_yaw, heading_tolerance, half_turn):
    """The action at the goal: STOP, or a turn towards the goal yaw (when ``has_goal_yaw``)
    while the heading is off by more than ``heading_tolerance`` and a turn brings it
    nearer; -1 when no turn can (the follower gives up)."""
    if not has_goal_yaw:
        return STOP
    error = _wrap(goal_yaw - yaw)
    if abs(error) > heading_tolerance and abs(_wrap(error - math.copysign(2 * half_turn, error))) < abs(error):
        return TURN_LEFT if error > 0 else TURN_RIGHT
    if abs(error) > heading_tolerance:
        return -1
    return STOP


@njit(cache=True)
def _aim(radius_cells, gap_cells, x0, z0, res, arc, lengths, points, x, z, s, lookaheads):
    """The farthest look-ahead point in sight of ``(x, z)`` from arc length ``s`` → (found,
    direction dx, dz to it). Its segments are sampled as NavMap.segment_free samples them
    all at once (one count of points, set by the longest)."""
    longest = 0.0
    for ahead in lookaheads:
        cx, cz, _ = point_at(arc, lengths, points, s + ahead)
        length = math.sqrt((cx - x) * (cx - x) + (cz - z) * (cz - z))
        longest = length if length > longest else longest
    fractions = sample_fractions(sample_count(longest, res / 4))
    for ahead in lookaheads:
        cx, cz, _ = point_at(arc, lengths, points, s + ahead)
        if trace(radius_cells, gap_cells, x0, z0, res, x, z, cx - x, cz - z, fractions) != BLOCKED:
            return True, cx - x, cz - z
    return False, 0.0, 0.0


@njit(cache=True)
def _step_heading(radius_cells, gap_cells, x0, z0, res, arc, lengths, points, x, z, yaw, s, window, turn_angle,
                  forward_step, substeps, heading_order, yaws):
    """The heading of the next forward step: straight on when free and shorter, else the free
    heading within the detour turns that leaves the least path ``(L − s') + |p' − P(s')|``
    → (found, x and z after the step, its yaw, the detour turns before it). ``yaws`` is
    scratch space, one per entry of ``heading_order``."""
    end = arc[-1]
    detour = (len(heading_order) - 1) // 2
    here_s, here_off = project(arc, lengths, points, x, z, s, window)
    here = end - here_s + here_off
    least = math.inf
    planned, planned_x, planned_z, planned_yaw, turns = False, 0.0, 0.0, 0.0, 0
    for k in range(len(heading_order)):
        option = heading_order[k]
        if option == 0:
            yaws[detour] = yaw
        else:
            step = 1 if option > 0 else -1  # turns reached one by one, as executed
            yaws[detour + option] = _wrap(yaws[detour + option - step] + step * turn_angle)
        option_yaw = yaws[detour + option]
        nx, nz, collided = forward_xz(radius_cells, gap_cells, x0, z0, res, x, z, option_yaw, forward_step, substeps)
        if collided:
            continue
        option_s, option_off = project(arc, lengths, points, nx, nz, s, window)
        left = end - option_s + option_off
        if option == 0 and left < here:
            return True, nx, nz, option_yaw, 0
        if left < least:
            least = left
            planned, planned_x, planned_z, planned_yaw, turns = True, nx, nz, option_yaw, option
    return planned, planned_x, planned_z, planned_yaw, turns


@njit(types.UniTuple(I8, 2)(
    *_STEP_ARGS, *_ARC, F8, F8, F8, B1,
    F8, F8, F8, F8, F8, VECTOR, VECTOR, F8, types.Array(I8, 1, "C", readonly=True), I8, F8, I8,
    types.Array(types.int8, 1, "C"), types.Array(F8, 2, "C"), I8,
), cache=True)
def follow(radius_cells, gap_cells, x0, z0, res, arc, lengths, points, goal_x, goal_z, goal_yaw, has_goal_yaw,
           goal_tolerance, heading_tolerance, half_turn, turn_angle, forward_step, substeps, lookaheads, window,
           heading_order, stall_steps, min_progress, max_steps, actions, poses, count):
    """Follow the path from pose ``poses[count]`` (x, z, yaw), writing each action to
    ``actions[count]`` and the pose after it to ``poses[count + 1]``.

    The clearance field (as :func:`a2data.lineofsight.trace` reads it) and the path's arc
    tables come first; then the goal, the goal yaw (when ``has_goal_yaw``), and the
    :class:`~a2data.expert.ExpertConfig` / :class:`~a2data.agent.AgentConfig` numbers in
    radians and metres: ``substeps`` the collision sample fractions of a forward step,
    ``lookaheads`` the aim distances (farthest first), ``heading_order`` the detour turns in
    the order tried (0, +1, −1, …). Returns (outcome, action count): :data:`STOPPED`,
    :data:`GAVE_UP`, or :data:`REPLAN` (the caller plans a new path from the last pose and
    calls again).

    Each step decides, in order: whether the goal is reached (:func:`_goal_action`);
    whether the path still gets nearer (else re-plan); where to aim (:func:`_aim`, kept
    while the pose and arc length stay); whether to turn towards the aim or step, and on
    which heading (:func:`_step_heading`)."""
    x, z, yaw = poses[count, 0], poses[count, 1], poses[count, 2]
    end = arc[-1]
    s, best_remaining, stalled = 0.0, math.inf, 0
    aim_known, key_x, key_z, key_s = False, 0.0, 0.0, 0.0  # the pose and arc length the kept aim is for
    aim_found, aim_yaw, aim_exact, aim_dx, aim_dz = False, 0.0, False, 0.0, 0.0  # heading and direction
    yaws = np.empty(len(heading_order))
    while count < max_steps:
        planned, planned_x, planned_z, planned_yaw = False, 0.0, 0.0, 0.0
        turns = 0
        if hypot(goal_x - x, goal_z - z) <= goal_tolerance:
            action = _goal_action(yaw, goal_yaw, has_goal_yaw, heading_tolerance, half_turn)
            if action < 0:
                return GAVE_UP, count
        else:
            s, off_path = project(arc, lengths, points, x, z, s, window)
            remaining = end - s + off_path
            if remaining < best_remaining - min_progress:
                best_remaining, stalled = remaining, 0
            else:
                stalled += 1
                if stalled > stall_steps:
                    return REPLAN, count
            if not (aim_known and x == key_x and z == key_z and s == key_s):
                aim_found, aim_dx, aim_dz = _aim(radius_cells, gap_cells, x0, z0, res, arc, lengths, points, x, z, s,
                                                 lookaheads)
                if aim_found:
                    aim_yaw, aim_exact = math.atan2(-aim_dx, -aim_dz), False  # yaw_from_direction
                aim_known, key_x, key_z, key_s = True, x, z, s
            if not aim_found:
                return REPLAN, count
            error, aim_yaw, aim_exact = _aim_error(aim_yaw, aim_exact, aim_dx, aim_dz, yaw, half_turn)
            if abs(error) > half_turn:
                action = TURN_LEFT if error > 0 else TURN_RIGHT
            else:
                planned, planned_x, planned_z, planned_yaw, turns = _step_heading(
                    radius_cells, gap_cells, x0, z0, res, arc, lengths, points, x, z, yaw, s, window, turn_angle,
                    forward_step, substeps, heading_order, yaws)
                if not planned:
                    return REPLAN, count
                action = MOVE_FORWARD
        # act: the detour turns, then the action
        for _ in range(abs(turns)):
            yaw = _wrap(yaw + (turn_angle if turns > 0 else -turn_angle))
            actions[count] = TURN_LEFT if turns > 0 else TURN_RIGHT
            count += 1
            poses[count, 0], poses[count, 1], poses[count, 2] = x, z, yaw
        if action == MOVE_FORWARD:
            if planned and planned_yaw == yaw:
                x, z = planned_x, planned_z
            else:
                x, z, _ = forward_xz(radius_cells, gap_cells, x0, z0, res, x, z, yaw, forward_step, substeps)
        elif action == TURN_LEFT:
            yaw = _wrap(yaw + turn_angle)
        elif action == TURN_RIGHT:
            yaw = _wrap(yaw - turn_angle)
        actions[count] = action
        count += 1
        poses[count, 0], poses[count, 1], poses[count, 2] = x, z, yaw
        if action == STOP:
            return STOPPED, count
    return GAVE_UP, count
