"""What an object's animation says about its motion: its pose at any (sub)frame, and its linear
and angular velocity at the bake's first frame as the animation's derivative there.

The derivative is a central difference over a small sub-frame step (`frame_set(frame,
subframe=...)`): eased keys, whose speed changes within a frame, give the speed at that instant
(a one-frame forward difference measured 0.67 m/s where the key's tangent said 2.4 m/s), and it
sees every kind of animation Blender evaluates (F-curves, drivers, constraints, parents) without
reading F-curves one by one.
"""

import math

import numpy as np
from mathutils import Matrix, Quaternion, Vector

# Half the central difference's step, in frames. Blender keeps matrices in float32 (7 digits), so
# the step must move a body well past its rounding: 0.05 frames turns a 90°/s spin by 6.5e-3 rad
# (float32 resolves 1e-7), while the difference's own error (h² times the third derivative, / 6)
# stays below 1e-4 of the speed for keys a few frames apart.
HALF_STEP_FRAMES = 0.05


def set_time(scene, frame):
    """Sets the scene to a fractional frame (Blender's subframe is 0 <= s < 1)."""
    whole = math.floor(frame)
    scene.frame_set(int(whole), subframe=float(frame - whole))


def is_animated(obj):
    """Whether anything may move the object over time: its own action, drivers, a parent's or a
    constraint target's animation."""
    seen = set()
    while obj is not None and obj.name not in seen:
        seen.add(obj.name)
        ad = obj.animation_data
        if ad and (ad.action or ad.drivers or (ad.nla_tracks and len(ad.nla_tracks))):
            return True
        if obj.constraints and len(obj.constraints):
            return True
        obj = obj.parent
    return False


def world_pose(obj):
    """(translation, unit quaternion, scale) of the object's world matrix now."""
    loc, rot, sca = obj.matrix_world.decompose()
    return loc.copy(), rot.normalized(), sca.copy()


def quat_row(q):
    """A quaternion as (w, x, y, z) with w >= 0, so successive rows of a path do not flip sign
    (q and -q are the same rotation; slerp between them would take the long way)."""
    q = Quaternion(q).normalized()
    if q.w < 0.0:
        q = -q
    return [q.w, q.x, q.y, q.z]


def continuous_quats(quats):
    """Quaternions sign-aligned with their predecessor (the shorter arc between rows)."""
    out = []
    for q in quats:
        q = Quaternion(q).normalized()
        if (out and out[-1].dot(q) < 0.0) or (not out and q.w < 0.0):
            q = -q
        out.append(q)
    return out


def start_velocity(scene, obj, local_point, fps, frame=None):
    """(linear velocity of `local_point` (object coordinates) in m/s, angular velocity in rad/s),
    both world-space, as the animation's central-difference derivative at `frame` (the scene's
    first frame by default). Restores the current frame. None for an object that does not move."""
    if not is_animated(obj):
        return None
    frame = scene.frame_start if frame is None else frame
    current = scene.frame_current, scene.frame_subframe
    h = HALF_STEP_FRAMES
    try:
        set_time(scene, frame - h)
        m0 = obj.matrix_world.copy()
        set_time(scene, frame + h)
        m1 = obj.matrix_world.copy()
    finally:
        scene.frame_set(current[0], subframe=current[1])
    dt = 2.0 * h / fps
    p = Vector(local_point)
    v = (m1 @ p - m0 @ p) / dt
    return v, angular_velocity(m0, m1, dt)


def angular_velocity(m0, m1, dt):
    """World angular velocity (rad/s) taking orientation m0 to m1 in dt: the axis-angle of
    R1 R0ᵀ over dt, computed in float64 from its skew part (mathutils' float32 quaternions round
    a small turn's cos to 1)."""
    r0 = np.array(m0.to_3x3().normalized(), dtype=np.float64)
    r1 = np.array(m1.to_3x3().normalized(), dtype=np.float64)
    rel = r1 @ r0.T
    skew = 0.5 * np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    s = float(np.linalg.norm(skew))
    if s < 1e-12:
        return Vector((0.0, 0.0, 0.0))
    angle = math.atan2(s, 0.5 * (np.trace(rel) - 1.0))
    return Vector(tuple(skew / s * (angle / dt)))


def rotation_degrees(q0, q1):
    """The angle (degrees) of the rotation taking q0 to q1."""
    d = Quaternion(q1).normalized() @ Quaternion(q0).normalized().conjugated()
    return math.degrees(2.0 * math.acos(min(1.0, abs(d.w))))


def compose(translation, quaternion, scale=1.0):
    """The 4×4 matrix of a rigid pose with a uniform scale."""
    return Matrix.Translation(translation) @ quaternion.to_matrix().to_4x4() @ Matrix.Scale(scale, 4)


def origin_rows(scene, obj, fps):
    """The object's origin pose at every frame of the scene's range, as path rows
    `[t, x, y, z, qw, qx, qy, qz]` (t in seconds from the first frame, quaternions
    sign-continuous); None when the pose never changes. Restores the current frame."""
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    current = scene.frame_current, scene.frame_subframe
    poses = []
    try:
        for f in frames:
            scene.frame_set(f)
            loc, rot, _ = world_pose(obj)
            poses.append((loc, rot))
    finally:
        scene.frame_set(current[0], subframe=current[1])
    quats = continuous_quats([q for _, q in poses])
    p0, q0 = poses[0][0], quats[0]
    if all((p - p0).length <= 1e-6 and rotation_degrees(q0, q) <= 1e-4 for (p, _), q in zip(poses, quats)):
        return None
    return [
        [round((f - frames[0]) / fps, 7)] + [round(float(c), 7) for c in p] + [round(float(c), 7) for c in q]
        for f, (p, _), q in zip(frames, poses, quats)
    ]
