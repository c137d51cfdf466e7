"""Live output to other applications over the VMC protocol (issue 13, ``--vmc HOST:PORT``).

The pose is sent, one OSC bundle per frame over UDP, as a VMC "performer" sends it to a
"marionette" (Unity with EVMC4U, VSeeFace, VMC4B in Blender, ...); a marionette usually
listens on port 39539. The protocol facts, from the VMC Protocol specification
(protocol.vmc.info, "Marionette spec", the performer -> marionette messages) and its
sample sender (sh-akira/VirtualMotionCaptureProtocol, sample/*/SampleBonesSendBundle.cs):

- ``/VMC/Ext/OK (int) loaded``: 1 while bones are being sent, 0 otherwise.
- ``/VMC/Ext/T (float) time``: the sender's relative time, s.
- ``/VMC/Ext/Root/Pos (string) "root", (float) p.x p.y p.z q.x q.y q.z q.w``: the absolute
  pose of the model's root object (the name is always "root").
- ``/VMC/Ext/Bone/Pos (string) name, (float) p.x p.y p.z q.x q.y q.z q.w`` per bone: the
  bone's *local* position and rotation (Unity ``Transform.localPosition`` /
  ``localRotation``, relative to its parent), ``name`` a ``UnityEngine.HumanBodyBones``
  name. Quaternions are (x, y, z, w).

*Convention (Unity).* Unity's frame is left-handed, x right, y up, z forward, metres. A
VRM avatar stands on y = 0 facing +z, symmetric about x = 0, in its T-pose: arms straight
out along ±x (its left arm along -x), legs straight down, feet pointing +z (VRM T-pose
specification, vrm-c/vrm-specification VRMC_vrm-1.0/tpose.md). In a normalised VRM 0.x
model, which VMC senders and receivers assume, every bone's rest local rotation is the
identity, so a local rotation *is* the rotation away from the T-pose.

*Convention (world -> Unity).* Our world is right-handed, z up (``conventions``); a subject
with heading 0 faces world +x, so their left is world +y. We map that onto the avatar's
facing +z::

    unity_x = -world_y      (the subject's right at heading 0)
    unity_y =  world_z      (up)
    unity_z =  world_x      (forward at heading 0)

``UNITY_FROM_WORLD`` is that matrix; its determinant is -1, the handedness flip. A proper
rotation ``R`` of world coordinates becomes ``M R Mᵀ`` in Unity coordinates, still proper;
Unity's quaternion maths on coordinates is the usual one (``v' = q v q*``), so the
quaternions below are the standard ones of those matrices, w >= 0.

*What is sent.* The root is fixed (the origin, identity): the avatar object stays where the
receiver put it, as it does with Virtual Motion Capture itself, and the motion is in the
bones, the hips carrying the body's translation and heading (so a receiver that applies
only the bones still walks and turns the avatar). 17 bones, parents first:

    Hips -> Spine -> Chest -> Neck -> Head
    Chest -> {Left,Right}UpperArm -> LowerArm -> Hand
    Hips  -> {Left,Right}UpperLeg -> LowerLeg -> Foot

Bones we do not measure (Shoulder, UpperChest, Toes, fingers, eyes) are not sent; a
receiver leaves them at their rest (identity) rotation, which makes them transparent: the
upper arm's rotation relative to the chest is the same whether or not a Shoulder bone sits
between them.

*Bone rotations* come from the joint positions alone (not from the 23 DOFs): each bone's
global rotation takes its rest frame, a primary direction and a secondary axis, to the
current one (:data:`_BONES`), and a local rotation is ``G_parentᵀ G``. Hips: pelvis -> neck
with the left -> right hip line; Spine: its point -> neck with the shoulder line; Chest:
rigid with the Spine; Neck: neck -> head centre with the chest's lateral axis; Head: head
centre -> head top. Upper arm / thigh: the bone with the limb's hinge axis, the normal of
the shoulder-elbow-wrist (hip-knee-ankle) plane; forearm / shank: the bone with the same
hinge axis, so the elbow and knee are pure hinges; hand / foot: the bone with the forearm's
/ shank's hinge axis. A straight limb has no plane: below ``_BEND_EPS`` the bend direction
is blended (smoothstep in the bend's sine) towards the rest bend direction carried along by
the shortest-arc swing from the rest bone direction (relative to the parent), so the twist
stays continuous and a near-straight limb's noise hardly twists it.

*Bone positions* are measured from the joints too: ``G_parentᵀ (p - p_parent)``. The bones
sit on our joints (Hips at the pelvis, UpperLeg at the hip, LowerLeg at the knee, Foot at
the ankle, UpperArm at the shoulder, LowerArm at the elbow, Hand at the wrist, Neck at the
neck base, Head at the head centre, where the neck pitch puts it); Spine and Chest at the
fractions ``_SPINE_AT`` / ``_CHEST_AT`` of pelvis -> neck. For a pose of the body model
with dims ``dims`` the local positions are the constant offsets of :func:`rest_skeleton`;
a receiver that applies bone positions gets our subject's proportions.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np

from blobmocap.body.model import BodyDims
from blobmocap.conventions import JOINT_INDEX, JOINTS
from blobmocap.errors import InputError

__all__ = [
    "BONES",
    "DEFAULT_PORT",
    "PARENT",
    "ROOT_POSE",
    "UNITY_FROM_WORLD",
    "VmcSender",
    "parse_host_port",
    "rest_skeleton",
    "vmc_bones",
]

#: The port a VMC marionette (receiver) usually listens on.
DEFAULT_PORT: Final[int] = 39539

#: Unity coordinates of a world vector: ``xyz_unity = UNITY_FROM_WORLD @ xyz_world``.
UNITY_FROM_WORLD: Final[np.ndarray] = np.array(
    [[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
)
UNITY_FROM_WORLD.flags.writeable = False

#: The bones sent (``HumanBodyBones`` names), parents before children, and each one's
#: parent (None: the root object).
PARENT: Final[dict[str, str | None]] = {
    "Hips": None,
    "Spine": "Hips",
    "Chest": "Spine",
    "Neck": "Chest",
    "Head": "Neck",
    "LeftUpperArm": "Chest",
    "LeftLowerArm": "LeftUpperArm",
    "LeftHand": "LeftLowerArm",
    "RightUpperArm": "Chest",
    "RightLowerArm": "RightUpperArm",
    "RightHand": "RightLowerArm",
    "LeftUpperLeg": "Hips",
    "LeftLowerLeg": "LeftUpperLeg",
    "LeftFoot": "LeftLowerLeg",
    "RightUpperLeg": "Hips",
    "RightLowerLeg": "RightUpperLeg",
    "RightFoot": "RightLowerLeg",
}
BONES: Final[tuple[str, ...]] = tuple(PARENT)

#: The root transform sent every frame: (position (3,) m, quaternion (x, y, z, w)), Unity.
ROOT_POSE: Final[tuple[tuple[float, float, float], tuple[float, float, float, float]]] = (
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 0.0, 1.0),
)

# Spine and Chest bones at these fractions of pelvis -> neck (we have one rigid torso; the
# points only need to sit on the trunk, roughly where an avatar's are).
_SPINE_AT: Final[float] = 0.2
_CHEST_AT: Final[float] = 0.55
# Below this |sin| of the bend (flexion) angle a limb counts as (nearly) straight and its
# plane is blended towards the swing-carried rest plane (module doc).
_BEND_EPS: Final[float] = math.sin(math.radians(5.0))
_TINY: Final[float] = 1e-9

_X: Final[np.ndarray] = np.array([1.0, 0.0, 0.0])
_Y: Final[np.ndarray] = np.array([0.0, 1.0, 0.0])
_Z: Final[np.ndarray] = np.array([0.0, 0.0, 1.0])

# Rest (T-pose) directions, Unity: bone direction u0, bend direction w0 (where the limb's
# far end goes when the middle joint flexes) and the hinge axis n0 = u0 × w0.
_ARM_U0: Final[dict[str, np.ndarray]] = {"Left": -_X, "Right": _X}
_ARM_W0: Final[np.ndarray] = _Z  # elbows point back: a flexing forearm swings forward
_LEG_U0: Final[np.ndarray] = -_Y
_LEG_W0: Final[np.ndarray] = -_Z  # knees point forward: a flexing shank swings back
_FOOT_U0: Final[np.ndarray] = _Z

_WORLD_JOINTS: Final[tuple[str, ...]] = JOINTS


def rest_skeleton(dims: BodyDims) -> dict[str, np.ndarray]:
    """The T-pose the rotations are relative to: global bone positions, Unity frame.

    Returns {bone: (3,) float64 m} for every name of :data:`BONES`, plus the end points
    "LeftHandTip", "RightHandTip", "LeftToeTip", "RightToeTip" and "HeadTop". The root at
    the origin, feet at the ankle height above y = 0, facing +z, arms along ±x (the left
    arm along -x), legs straight down, feet pointing +z: the body model's rest pose
    (``model.REST_DOFS``) standing, mapped by :data:`UNITY_FROM_WORLD`.
    """
    d = dims
    hips_y = d.thigh + d.shank + d.ankle_height
    out = {
        "Hips": np.array([0.0, hips_y, 0.0]),
        "Spine": np.array([0.0, hips_y + _SPINE_AT * d.neck_height, 0.0]),
        "Chest": np.array([0.0, hips_y + _CHEST_AT * d.neck_height, 0.0]),
        "Neck": np.array([0.0, hips_y + d.neck_height, 0.0]),
        "Head": np.array([0.0, hips_y + d.neck_height + d.head_center, 0.0]),
        "HeadTop": np.array([0.0, hips_y + d.neck_height + d.head_top, 0.0]),
    }
    for side, sign in (("Left", -1.0), ("Right", 1.0)):
        shoulder = np.array([sign * d.shoulder_half_width, hips_y + d.shoulder_height, 0.0])
        out[f"{side}UpperArm"] = shoulder
        out[f"{side}LowerArm"] = shoulder + sign * d.upper_arm * _X
        out[f"{side}Hand"] = shoulder + sign * (d.upper_arm + d.forearm) * _X
        out[f"{side}HandTip"] = shoulder + sign * (d.upper_arm + d.forearm + d.hand) * _X
        hip = np.array([sign * d.hip_half_width, hips_y, 0.0])
        out[f"{side}UpperLeg"] = hip
        out[f"{side}LowerLeg"] = hip - d.thigh * _Y
        out[f"{side}Foot"] = hip - (d.thigh + d.shank) * _Y
        out[f"{side}ToeTip"] = out[f"{side}Foot"] + d.foot * _Z
    return out


# ------------------------------------------------------------------------------ maths
def _norm(v: np.ndarray) -> float:
    return math.hypot(*v.tolist())


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two (3,) vectors (np.cross costs ~30x more on one pair)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _unit_or(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = _norm(v)
    return v / n if n > _TINY else fallback


def _frame(primary: np.ndarray, secondary: np.ndarray, alt: np.ndarray) -> np.ndarray:
    """(3, 3) orthonormal columns: unit(primary), secondary made ⟂ to it, their cross.

    ``alt`` replaces ``secondary`` where that is (nearly) parallel to the primary, and a
    coordinate axis replaces both where they are (degenerate joints: never NaN).
    """
    e1 = primary / _norm(primary)
    e2 = secondary - (secondary @ e1) * e1
    if _norm(e2) <= 1e-6 * max(_norm(secondary), _TINY):
        e2 = alt - (alt @ e1) * e1
        if _norm(e2) <= 1e-6 * max(_norm(alt), _TINY):  # degenerate input: any ⟂ axis
            axis = np.eye(3)[int(np.argmin(np.abs(e1)))]
            e2 = axis - (axis @ e1) * e1
    e2 = e2 / _norm(e2)
    return np.column_stack([e1, e2, _cross(e1, e2)])


def _swing(a: np.ndarray, b: np.ndarray, v: np.ndarray, pole_axis: np.ndarray) -> np.ndarray:
    """v rotated by the shortest-arc rotation taking unit a to unit b (Rodrigues).

    At b = -a (no shortest arc) the half turn about ``pole_axis`` (⟂ a) is used.
    """
    c = float(a @ b)
    if 1.0 + c < 1e-9:
        return 2.0 * float(pole_axis @ v) * pole_axis - v
    k = _cross(a, b)
    return c * v + _cross(k, v) + k * (float(k @ v) / (1.0 + c))


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 0.0))
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 0.0))
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    q /= _norm(q)
    return -q if q[3] < 0.0 else q


def _limb(
    parent_R: np.ndarray,
    root: np.ndarray,
    mid: np.ndarray,
    end: np.ndarray,
    tip: np.ndarray,
    u0: np.ndarray,
    w0: np.ndarray,
    tip0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Global rotations of a limb's three bones (upper, lower, end), Unity frame.

    parent_R : (3, 3) the parent bone's global rotation. root, mid, end, tip : (3,) the
    shoulder/hip, elbow/knee, wrist/ankle, hand tip/toe. u0, w0 : rest bone and bend
    directions (parent frame = global at rest); tip0 : rest direction of the end bone.
    """
    n0 = _cross(u0, w0)
    u = _unit_or(mid - root, parent_R @ u0)
    v = _unit_or(end - mid, u)
    # Where the far end goes, ⟂ to the upper bone: the limb plane (the module doc).
    bend = v - (v @ u) * u
    s = _norm(bend)
    w_ref = parent_R @ _swing(u0, parent_R.T @ u, w0, w0)
    x = min(s / _BEND_EPS, 1.0)
    t = x * x * (3.0 - 2.0 * x)  # smoothstep: noise on a straight limb barely twists it
    w = (t / s) * bend + (1.0 - t) * w_ref if s > _TINY else w_ref
    n = _cross(u, w)
    if _norm(n) <= _TINY:
        n = _cross(u, w_ref)
    rest_upper = _frame(u0, n0, w0)
    upper = _frame(u, n, w_ref) @ rest_upper.T
    lower = _frame(v, n, upper @ w0) @ rest_upper.T
    hinge = lower @ n0
    tip_dir = _unit_or(tip - end, lower @ tip0)
    side0 = _cross(tip0, n0)  # ⟂ to both: the fallback where the hinge meets the end bone
    end_R = _frame(tip_dir, hinge, lower @ side0) @ _frame(tip0, n0, side0).T
    return upper, lower, end_R


def vmc_bones(joints: np.ndarray, dims: BodyDims) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The VMC bone transforms of one pose: local position and local rotation per bone.

    joints : (J, 3) float, m, world frame, ``conventions.JOINTS`` order (finite).
    dims : the subject's body dimensions: the rest skeleton (:func:`rest_skeleton`) whose
        offsets the local positions equal for a pose of the body model with these dims
        (the pose stage's poses). Rotations and positions are measured from ``joints``, so
        any joints (a BVH clip's, say) are reproduced exactly.
    Returns {bone: (pos (3,) float64 m, quat (4,) float64 (x, y, z, w))} in :data:`BONES`
    order, Unity frame, relative to the bone's :data:`PARENT` (the Hips: to the root,
    :data:`ROOT_POSE`, i.e. the Unity world). Identity rotations = the T-pose.

    Convention: see the module docstring (axes, rest pose, how each rotation is defined).
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape != (len(_WORLD_JOINTS), 3):
        raise ValueError(f"joints: expected ({len(_WORLD_JOINTS)}, 3), got {joints.shape}")
    if not np.all(np.isfinite(joints)):
        raise ValueError("joints: expected finite values, got NaN or inf")
    if not isinstance(dims, BodyDims):
        raise ValueError(f"dims: expected BodyDims, got {type(dims).__name__}")
    ju = joints @ UNITY_FROM_WORLD.T

    def p(name: str) -> np.ndarray:
        return ju[JOINT_INDEX[name]]

    pelvis, neck, head = p("pelvis"), p("neck"), p("head")
    pos: dict[str, np.ndarray] = {}
    rot: dict[str, np.ndarray] = {}

    hips_lateral = p("right_hip") - p("left_hip")
    shoulder_lateral = p("right_shoulder") - p("left_shoulder")
    up = _unit_or(neck - pelvis, _Y)
    rest_trunk = _frame(_Y, _X, _Z)
    pos["Hips"] = pelvis
    rot["Hips"] = _frame(up, hips_lateral, shoulder_lateral) @ rest_trunk.T
    torso = _norm(neck - pelvis)
    pos["Spine"] = pelvis + _SPINE_AT * torso * up
    pos["Chest"] = pelvis + _CHEST_AT * torso * up
    spine_up = _unit_or(neck - pos["Spine"], up)
    rot["Spine"] = _frame(spine_up, shoulder_lateral, rot["Hips"] @ _X) @ rest_trunk.T
    rot["Chest"] = rot["Spine"]
    chest = rot["Chest"]
    pos["Neck"] = neck
    rot["Neck"] = _frame(_unit_or(head - neck, chest @ _Y), chest @ _X, chest @ _Z) @ rest_trunk.T
    pos["Head"] = head
    nk = rot["Neck"]
    rot["Head"] = _frame(_unit_or(p("head_top") - head, nk @ _Y), nk @ _X, nk @ _Z) @ rest_trunk.T

    for side in ("Left", "Right"):
        s = side.lower()
        arm = _limb(
            chest, p(f"{s}_shoulder"), p(f"{s}_elbow"), p(f"{s}_wrist"), p(f"{s}_hand_tip"),
            _ARM_U0[side], _ARM_W0, _ARM_U0[side],
        )
        arm_joints = ("shoulder", "elbow", "wrist")
        for bone, joint, R in zip(("UpperArm", "LowerArm", "Hand"), arm_joints, arm, strict=True):
            pos[side + bone], rot[side + bone] = p(f"{s}_{joint}"), R
        leg = _limb(
            rot["Hips"], p(f"{s}_hip"), p(f"{s}_knee"), p(f"{s}_ankle"), p(f"{s}_toe"),
            _LEG_U0, _LEG_W0, _FOOT_U0,
        )
        leg_joints = ("hip", "knee", "ankle")
        for bone, joint, R in zip(("UpperLeg", "LowerLeg", "Foot"), leg_joints, leg, strict=True):
            pos[side + bone], rot[side + bone] = p(f"{s}_{joint}"), R

    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for bone, parent in PARENT.items():
        if parent is None:
            out[bone] = (pos[bone].copy(), _quat(rot[bone]))
        else:
            Rp = rot[parent]
            out[bone] = (Rp.T @ (pos[bone] - pos[parent]), _quat(Rp.T @ rot[bone]))
    return out


# --------------------------------------------------------------------------- network
def parse_host_port(text: str) -> tuple[str, int]:
    """``"HOST:PORT"`` (``"[IPv6]:PORT"`` for an IPv6 address) -> (host, port).

    The port is 1..65535 (VMC receivers usually listen on 39539). Bad input raises
    ``InputError("--vmc", problem)``.
    """
    raw = text.strip() if isinstance(text, str) else ""
    expected = f"expected HOST:PORT, e.g. 127.0.0.1:{DEFAULT_PORT}; got {text!r}"
    if raw.startswith("["):
        close = raw.find("]")
        if close < 0 or raw[close + 1 : close + 2] != ":":
            raise InputError("--vmc", expected)
        host, port_text = raw[1:close], raw[close + 2 :]
    else:
        if raw.count(":") != 1:
            problem = expected
            if raw.count(":") > 1:
                problem += " (write an IPv6 address in brackets: [::1]:39539)"
            raise InputError("--vmc", problem)
        host, port_text = raw.split(":")
    host = host.strip()
    if not host:
        raise InputError("--vmc", f"no host before the port: {expected}")
    if not port_text.strip().isdigit():
        raise InputError("--vmc", f"the port must be a number 1..65535; {expected}")
    port = int(port_text)
    if not 1 <= port <= 65535:
        raise InputError("--vmc", f"the port must be 1..65535, got {port}")
    return host, port


class VmcSender:
    """Sends each pose as one VMC bundle (OSC over UDP) to ``host:port``.

    dims : the subject's body dimensions (:func:`vmc_bones`). UDP never blocks the
    pipeline: with no receiver the packets are lost. ``send`` does not raise on a network
    error (a live run goes on); it counts them in ``errors`` and keeps the last message
    in ``last_error``. A host name that does not resolve raises ``InputError("--vmc", ...)``
    at construction.
    """

    def __init__(self, host: str, port: int, dims: BodyDims) -> None:
        from pythonosc import udp_client

        if not isinstance(dims, BodyDims):
            raise ValueError(f"dims: expected BodyDims, got {type(dims).__name__}")
        try:
            self._client = udp_client.UDPClient(host, int(port))
        except OSError as exc:  # socket.gaierror: an unknown host
            raise InputError("--vmc", f"cannot reach {host}:{port}: {exc}") from exc
        self.host, self.port, self.dims = host, int(port), dims
        self.sent = 0
        self.errors = 0
        self.last_error: str | None = None

    def bundle(self, joints: np.ndarray | None, t_s: float):
        """The OSC bundle of one frame (``pythonosc.osc_bundle.OscBundle``).

        joints : (J, 3) m world, or None / not all finite: then no bones, OK = 0.
        Contents, in order: Root/Pos, Bone/Pos per bone of :data:`BONES`, OK, T.
        """
        from pythonosc import osc_bundle_builder, osc_message_builder

        def message(address: str, args: list[tuple[object, str]]):
            b = osc_message_builder.OscMessageBuilder(address=address)
            for value, kind in args:
                b.add_arg(value, kind)
            return b.build()

        def transform(address: str, name: str, xyz, quat):
            vals = [(name, "s")] + [(float(v), "f") for v in (*xyz, *quat)]
            return message(address, vals)

        builder = osc_bundle_builder.OscBundleBuilder(osc_bundle_builder.IMMEDIATELY)
        ok = joints is not None and bool(np.all(np.isfinite(joints)))
        if ok:
            builder.add_content(transform("/VMC/Ext/Root/Pos", "root", *ROOT_POSE))
            for name, (xyz, quat) in vmc_bones(joints, self.dims).items():
                builder.add_content(transform("/VMC/Ext/Bone/Pos", name, xyz, quat))
        builder.add_content(message("/VMC/Ext/OK", [(1 if ok else 0, "i")]))
        builder.add_content(message("/VMC/Ext/T", [(float(t_s), "f")]))
        return builder.build()

    def send(self, pose, t_s: float) -> None:
        """Send one frame: ``pose`` a ``types.Pose`` (its ``joints``), ``t_s`` the time, s."""
        joints = None if pose is None else np.asarray(pose.joints, dtype=np.float64)
        packet = self.bundle(joints, t_s)
        try:
            self._client.send(packet)
        except OSError as exc:  # e.g. network unreachable: count it, the capture goes on
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            return
        self.sent += 1

    def close(self) -> None:
        """Close the socket (idempotent)."""
        client, self._client = getattr(self, "_client", None), None
        if client is not None:
            client.close()

    def __enter__(self) -> VmcSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

