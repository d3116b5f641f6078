"""The compiled solve: bone rotations from joint positions, frame by frame, bone by bone.

The method is :mod:`.rotations`'s (swing from the rest direction in the parent's frame,
then a twist weighed from the bone's sources); this module is its loop, compiled, since a
live stream solves one frame at a time and numpy's per-call cost would be most of it. Every
helper is in this file, so numba's cache, which watches the file, never runs stale code.

Shapes: ``F`` frames, ``J`` joints, ``B`` bones, up to ``S`` twist sources per bone of up
to ``Q`` joint pairs each. Rotations are row-major ``3 × 3``, acting on column vectors.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["KERNELS", "quaternions", "solve_frames", "unity_frames"]


@njit(cache=True)
def _smoothstep(x):
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * (3.0 - 2.0 * x)


@njit(cache=True)
def _matmul(a, b, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True)
def _t_times(m, v, out):
    """``out = mᵀ v``."""
    for i in range(3):
        out[i] = m[0, i] * v[0] + m[1, i] * v[1] + m[2, i] * v[2]


@njit(cache=True)
def _pelvis(p, left, right, root, spine, out):
    """The pelvis frame of one frame's positions ``p`` (J, 3) into ``out`` (3, 3): columns
    x (left hip to right hip), y (toward the spine, square to x), z = x × y."""
    x0, x1, x2 = p[right, 0] - p[left, 0], p[right, 1] - p[left, 1], p[right, 2] - p[left, 2]
    n = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    s0, s1, s2 = p[spine, 0] - p[root, 0], p[spine, 1] - p[root, 1], p[spine, 2] - p[root, 2]
    along = s0 * x0 + s1 * x1 + s2 * x2
    s0, s1, s2 = s0 - along * x0, s1 - along * x1, s2 - along * x2
    n = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    y0, y1, y2 = s0 / n, s1 / n, s2 / n
    out[0, 0], out[1, 0], out[2, 0] = x0, x1, x2
    out[0, 1], out[1, 1], out[2, 1] = y0, y1, y2
    out[0, 2], out[1, 2], out[2, 2] = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0


@njit(cache=True)
def _swing(r, d, half_axis, out):
    """The least rotation taking unit ``r`` to unit ``d`` into ``out``."""
    c = r[0] * d[0] + r[1] * d[1] + r[2] * d[2]
    if c < -1.0 + 1e-6:  # against the rest direction: a half turn about a square axis
        for i in range(3):
            for j in range(3):
                out[i, j] = 2.0 * half_axis[i] * half_axis[j] - (1.0 if i == j else 0.0)
        return
    k0 = r[1] * d[2] - r[2] * d[1]
    k1 = r[2] * d[0] - r[0] * d[2]
    k2 = r[0] * d[1] - r[1] * d[0]
    scale = 1.0 / (1.0 + c)
    # I + K + K² / (1 + c), K the cross-product matrix of k = r × d; K² = k kᵀ - |k|² I
    kk = k0 * k0 + k1 * k1 + k2 * k2
    out[0, 0] = 1.0 + scale * (k0 * k0 - kk)
    out[1, 1] = 1.0 + scale * (k1 * k1 - kk)
    out[2, 2] = 1.0 + scale * (k2 * k2 - kk)
    out[0, 1] = -k2 + scale * k0 * k1
    out[1, 0] = k2 + scale * k0 * k1
    out[0, 2] = k1 + scale * k0 * k2
    out[2, 0] = -k1 + scale * k0 * k2
    out[1, 2] = -k0 + scale * k1 * k2
    out[2, 1] = k0 + scale * k1 * k2


@njit(cache=True)
def _about(axis, cos, sin, out):
    """The rotation about unit ``axis`` by the angle of ``cos`` and ``sin``, into ``out``."""
    x, y, z = axis[0], axis[1], axis[2]
    t = 1.0 - cos
    out[0, 0], out[0, 1], out[0, 2] = cos + t * x * x, t * x * y - sin * z, t * x * z + sin * y
    out[1, 0], out[1, 1], out[1, 2] = t * x * y + sin * z, cos + t * y * y, t * y * z - sin * x
    out[2, 0], out[2, 1], out[2, 2] = t * x * z - sin * y, t * y * z + sin * x, cos + t * z * z


@njit(cache=True)
def _twist(p, parent, d, swing, b, n_sources, n_pairs, pairs, references, unsure, sure,
           out):
    """The twist about ``d`` (parent frame) that bone ``b``'s sources ask for, into
    ``out``."""
    re, im, left = 0.0, 0.0, 1.0
    v, world, u = np.empty(3), np.empty(3), np.empty(3)
    for s in range(n_sources[b]):
        world[0] = world[1] = world[2] = 0.0
        for q in range(n_pairs[b, s]):
            start, end = pairs[b, s, q, 0], pairs[b, s, q, 1]
            w0, w1, w2 = p[end, 0] - p[start, 0], p[end, 1] - p[start, 1], p[end, 2] - p[start, 2]
            nw = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            world[0] += w0 / nw
            world[1] += w1 / nw
            world[2] += w2 / nw
        _t_times(parent, world, v)
        along = v[0] * d[0] + v[1] * d[1] + v[2] * d[2]
        q0, q1, q2 = v[0] - along * d[0], v[1] - along * d[1], v[2] - along * d[2]
        nq = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        nv = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if not (nq > 0.0 and nv > 0.0):  # missing joints (NaN fails both) or degenerate
            continue
        weight = _smoothstep((nq / nv - unsure) / (sure - unsure))
        if weight <= 0.0:
            continue
        q0, q1, q2 = q0 / nq, q1 / nq, q2 / nq
        r = references[b, s]
        for i in range(3):
            u[i] = swing[i, 0] * r[0] + swing[i, 1] * r[1] + swing[i, 2] * r[2]
        cos = u[0] * q0 + u[1] * q1 + u[2] * q2
        sin = (d[0] * (u[1] * q2 - u[2] * q1) + d[1] * (u[2] * q0 - u[0] * q2)
               + d[2] * (u[0] * q1 - u[1] * q0))
        share = weight * left
        re += share * cos
        im += share * sin
        left *= 1.0 - weight
    re += left
    norm = np.sqrt(re * re + im * im)
    _about(d, re / norm, im / norm, out)


@njit(cache=True)
def solve_frames(positions, root, left_hip, right_hip, spine, heads, tails, parents, rest,
                 half_axes, n_sources, n_pairs, pairs, references, unsure, sure):
    """World rotations of the pelvis ``(F, 3, 3)`` and of every bone ``(F, B, 3, 3)`` from
    ``positions`` ``(F, J, 3)``; NaN where a bone's joints or its ancestors' are missing.

    ``heads``, ``tails``, ``parents`` ``(B,)``: each bone's joints and parent bone (-1: the
    pelvis), parents first; ``rest``, ``half_axes`` ``(B, 3)``: rest directions and an axis
    square to each; ``n_sources`` ``(B,)``, ``n_pairs`` ``(B, S)``, ``pairs``
    ``(B, S, Q, 2)`` and ``references`` ``(B, S, 3)``: the twist sources; ``unsure`` and
    ``sure``: the sines over which a source comes to count.
    """
    n_frames, n_bones = positions.shape[0], heads.shape[0]
    pelvis = np.full((n_frames, 3, 3), np.nan)
    bones = np.full((n_frames, n_bones, 3, 3), np.nan)
    swing, twist, local = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    w, d = np.empty(3), np.empty(3)
    for f in range(n_frames):
        p = positions[f]
        _pelvis(p, left_hip, right_hip, root, spine, pelvis[f])
        for b in range(n_bones):
            parent = pelvis[f] if parents[b] < 0 else bones[f, parents[b]]
            for i in range(3):
                w[i] = p[tails[b], i] - p[heads[b], i]
            n = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
            if not (n > 0.0) or np.isnan(parent[0, 0]):
                continue
            for i in range(3):
                w[i] /= n
            _t_times(parent, w, d)
            _swing(rest[b], d, half_axes[b], swing)
            if n_sources[b] > 0:
                _twist(p, parent, d, swing, b, n_sources, n_pairs, pairs, references,
                       unsure, sure, twist)
                _matmul(twist, swing, local)
            else:
                for i in range(3):
                    for j in range(3):
                        local[i, j] = swing[i, j]
            _matmul(parent, local, bones[f, b])
    return pelvis, bones


@njit(cache=True)
def _quaternion(m, out):
    """Unit quaternion ``(x, y, z, w)``, ``w >= 0``, of rotation ``m`` into ``out`` (the
    largest-component method: stable at every angle)."""
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace >= m[0, 0] and trace >= m[1, 1] and trace >= m[2, 2]:
        x, y, z, w = m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], 1.0 + trace
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        x = 1.0 + m[0, 0] - m[1, 1] - m[2, 2]
        y, z, w = m[0, 1] + m[1, 0], m[0, 2] + m[2, 0], m[2, 1] - m[1, 2]
    elif m[1, 1] >= m[2, 2]:
        y = 1.0 - m[0, 0] + m[1, 1] - m[2, 2]
        x, z, w = m[0, 1] + m[1, 0], m[1, 2] + m[2, 1], m[0, 2] - m[2, 0]
    else:
        z = 1.0 - m[0, 0] - m[1, 1] + m[2, 2]
        x, y, w = m[0, 2] + m[2, 0], m[1, 2] + m[2, 1], m[1, 0] - m[0, 1]
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if w < 0.0:
        n = -n
    out[0], out[1], out[2], out[3] = x / n, y / n, z / n, w / n


@njit(cache=True)
def quaternions(rotations):
    """``(N, 4)`` quaternions ``(x, y, z, w)`` of ``(N, 3, 3)`` rotations."""
    out = np.empty((rotations.shape[0], 4))
    for i in range(rotations.shape[0]):
        _quaternion(rotations[i], out[i])
    return out


@njit(cache=True)
def unity_frames(positions, pelvis, bones, bone, parent, head, start):
    """Each Unity bone's local pose, in Unity's frame, ``(F, U, 7)``: position ``x y z``
    (metres) and rotation ``x y z w``.

    ``bone`` ``(U,)``: the rig bone behind each Unity bone (-1: the hips, whose pose is the
    pelvis's, relative to the world); ``parent`` ``(U,)``: the rig bone of its Unity parent
    (-1: the hips); ``head`` ``(U,)``: the joint it starts at; ``start`` ``(U,)``: the joint
    its Unity parent starts at.
    A local position is the bone's start from its parent's, in the parent's frame; a local
    rotation is the parent's world rotation undone. Unity is left-handed: z flips, so a
    position ``(x, y, -z)`` and a rotation ``(-x, -y, z, w)``.
    """
    n_frames, n_unity = positions.shape[0], bone.shape[0]
    out = np.full((n_frames, n_unity, 7), np.nan)
    local = np.empty((3, 3))
    offset, moved, q = np.empty(3), np.empty(3), np.empty(4)
    for f in range(n_frames):
        for u in range(n_unity):
            world = pelvis[f] if bone[u] < 0 else bones[f, bone[u]]
            for i in range(3):
                offset[i] = positions[f, head[u], i]
            if bone[u] < 0:  # the hips: the world pose
                for i in range(3):
                    moved[i] = offset[i]
                    for j in range(3):
                        local[i, j] = world[i, j]
            else:
                above = pelvis[f] if parent[u] < 0 else bones[f, parent[u]]
                for i in range(3):
                    offset[i] -= positions[f, start[u], i]
                _t_times(above, offset, moved)
                for i in range(3):
                    for j in range(3):
                        local[i, j] = (above[0, i] * world[0, j] + above[1, i] * world[1, j]
                                       + above[2, i] * world[2, j])
            _quaternion(local, q)
            out[f, u, 0], out[f, u, 1], out[f, u, 2] = moved[0], moved[1], -moved[2]
            out[f, u, 3], out[f, u, 4], out[f, u, 5], out[f, u, 6] = -q[0], -q[1], q[2], q[3]
    return out


#: The compiled entry points (for the cache check before a first run).
KERNELS = (solve_frames, unity_frames, quaternions)
