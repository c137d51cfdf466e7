"""VMC output (io/vmc.py): bone maths, the wire format, and a receiver that rebuilds the body.

The receiver side here is written independently of the sender: Unity's humanoid hierarchy
(with the bones we do not send, which a receiver leaves at identity), forward kinematics
``p = p_parent + G_parent · local_pos``, ``G = G_parent · R(local_quat)`` with the textbook
quaternion rotation, and the world <-> Unity map written out again. Tolerances: 1e-9 m
in float64 (the pure function), 0.01 mm over the wire (the issue asks for 1 mm; OSC floats
are float32, ~1e-7 m here).
Poses: the rest T-pose, standing poses at several headings, seeded random poses of the
body model (bent and exactly straight limbs) and frames of the shipped CMU walk (joints
that no rigid model made: bone lengths and the torso shape vary).
"""

from __future__ import annotations

import math
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from blobmocap.body.ik import pose_joints
from blobmocap.body.model import DOF_INDEX, REST_DOFS, BodyDims, standing_dofs
from blobmocap.conventions import JOINT_INDEX, JOINTS
from blobmocap.errors import InputError
from blobmocap.io import vmc
from blobmocap.types import Pose

DIMS = BodyDims.from_height(1.70)
DATA = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data"
DEMO = DATA / "cmu_131_01_walk_30fps.bvh"

# Unity's humanoid hierarchy (UnityEngine.HumanBodyBones), the body bones: a receiver's
# avatar has these; the ones we do not send keep their rest (identity) local rotation.
UNITY_PARENT = {
    "Hips": None,
    "Spine": "Hips",
    "Chest": "Spine",
    "UpperChest": "Chest",
    "Neck": "UpperChest",
    "Head": "Neck",
    "LeftShoulder": "UpperChest",
    "LeftUpperArm": "LeftShoulder",
    "LeftLowerArm": "LeftUpperArm",
    "LeftHand": "LeftLowerArm",
    "RightShoulder": "UpperChest",
    "RightUpperArm": "RightShoulder",
    "RightLowerArm": "RightUpperArm",
    "RightHand": "RightLowerArm",
    "LeftUpperLeg": "Hips",
    "LeftLowerLeg": "LeftUpperLeg",
    "LeftFoot": "LeftLowerLeg",
    "LeftToes": "LeftFoot",
    "RightUpperLeg": "Hips",
    "RightLowerLeg": "RightUpperLeg",
    "RightFoot": "RightLowerLeg",
    "RightToes": "RightFoot",
}
# Which of our joints each bone sits on.
BONE_JOINT = {
    "Hips": "pelvis", "Neck": "neck", "Head": "head",
    **{f"{S}{b}": f"{s}_{j}" for S, s in (("Left", "left"), ("Right", "right"))
       for b, j in (("UpperArm", "shoulder"), ("LowerArm", "elbow"), ("Hand", "wrist"),
                    ("UpperLeg", "hip"), ("LowerLeg", "knee"), ("Foot", "ankle"))},
}
# End bones: the rest direction (Unity) that must point at the end joint.
END_DIRECTION = {
    "LeftHand": ((-1.0, 0.0, 0.0), "left_wrist", "left_hand_tip"),
    "RightHand": ((1.0, 0.0, 0.0), "right_wrist", "right_hand_tip"),
    "LeftFoot": ((0.0, 0.0, 1.0), "left_ankle", "left_toe"),
    "RightFoot": ((0.0, 0.0, 1.0), "right_ankle", "right_toe"),
    "Head": ((0.0, 1.0, 0.0), "head", "head_top"),
}


def to_unity(xyz_world: np.ndarray) -> np.ndarray:
    """Unity x = -world y (the right at heading 0), y = world z (up), z = world x."""
    x, y, z = np.moveaxis(np.asarray(xyz_world, float), -1, 0)
    return np.stack([-y, z, x], axis=-1)


def to_world(xyz_unity: np.ndarray) -> np.ndarray:
    ux, uy, uz = np.moveaxis(np.asarray(xyz_unity, float), -1, 0)
    return np.stack([uz, -ux, uy], axis=-1)


def quat_rotate(q, v) -> np.ndarray:
    """Rotate v by the unit quaternion q = (x, y, z, w): q v q*."""
    qv, w = np.asarray(q[:3], float), float(q[3])
    t = 2.0 * np.cross(qv, v)
    return np.asarray(v, float) + w * t + np.cross(qv, t)


def quat_matrix(q) -> np.ndarray:
    return np.column_stack([quat_rotate(q, e) for e in np.eye(3)])


def rebuild(root, bones: dict) -> tuple[dict, dict]:
    """Receiver-side FK: global positions (Unity, m) and rotations of the received bones."""
    root_p, root_q = np.asarray(root[0], float), root[1]
    P, G = {}, {}
    for name in UNITY_PARENT:  # parents first
        if name not in bones:
            continue
        parent = UNITY_PARENT[name]
        while parent is not None and parent not in bones:  # an unsent bone: identity
            parent = UNITY_PARENT[parent]
        Pp, Gp = (root_p, quat_matrix(root_q)) if parent is None else (P[parent], G[parent])
        pos, q = bones[name]
        P[name] = Pp + Gp @ np.asarray(pos, float)
        G[name] = Gp @ quat_matrix(q)
    return P, G


def check_rebuilt(joints: np.ndarray, root, bones: dict, tol: float) -> None:
    P, G = rebuild(root, bones)
    assert set(P) == set(vmc.BONES)
    for bone, joint in BONE_JOINT.items():
        err = np.linalg.norm(to_world(P[bone]) - joints[JOINT_INDEX[joint]])
        assert err < tol, f"{bone} vs {joint}: {err * 1e3:.4f} mm"
    for bone, (rest_dir, a, b) in END_DIRECTION.items():
        d = to_unity(joints[JOINT_INDEX[b]] - joints[JOINT_INDEX[a]])
        err = np.linalg.norm(G[bone] @ np.array(rest_dir) - d / np.linalg.norm(d))
        assert err < tol, f"{bone} direction: {err:.2e}"


# ----------------------------------------------------------------------------- poses
def random_dofs(rng: np.random.Generator, n: int, *, straight: bool = False) -> np.ndarray:
    """Plausible poses of the body model: random heading and lean, limbs over their range."""
    out = []
    for _ in range(n):
        xy = tuple(rng.uniform(-1.5, 1.5, 2))
        d = standing_dofs(DIMS, xy=xy, heading=rng.uniform(-math.pi, math.pi))
        d[3:5] = rng.normal(0.0, 0.15, 2)
        for side, sign in (("left", 1.0), ("right", -1.0)):
            arm, leg = f"{side}_arm", f"{side}_leg"
            d[DOF_INDEX[f"{arm}_lat"]] = rng.uniform(-1.4, 1.2)
            d[DOF_INDEX[f"{arm}_lon"]] = sign * math.pi / 2 + rng.uniform(-1.3, 1.3)
            d[DOF_INDEX[f"{arm}_swivel"]] = rng.uniform(-1.0, 1.5)
            d[DOF_INDEX[f"{arm}_flex"]] = 0.0 if straight else rng.uniform(0.2, 2.2)
            d[DOF_INDEX[f"{leg}_lat"]] = -math.pi / 2 + rng.uniform(0.0, 0.9)
            d[DOF_INDEX[f"{leg}_lon"]] = rng.uniform(-1.0, 1.0)
            d[DOF_INDEX[f"{leg}_swivel"]] = rng.uniform(-0.5, 0.5)
            d[DOF_INDEX[f"{leg}_flex"]] = 0.0 if straight else rng.uniform(0.2, 1.8)
        d[DOF_INDEX["neck_pitch"]] = rng.uniform(-0.4, 0.5)
        out.append(d)
    return np.array(out)


def rest_pose_dofs() -> np.ndarray:
    d = REST_DOFS.copy()
    d[2] = DIMS.thigh + DIMS.shank + DIMS.ankle_height
    return d


@pytest.fixture(scope="module")
def walk() -> tuple[np.ndarray, BodyDims]:
    from blobmocap.body.retarget import load_motion

    motion = load_motion(DEMO, height_m=1.70)
    return motion.joints[::20], BodyDims.from_joints(motion.joints)


# ------------------------------------------------------------------------ the maths
def test_rest_pose_is_identity_with_the_rest_skeleton_offsets() -> None:
    bones = vmc.vmc_bones(pose_joints(rest_pose_dofs(), DIMS), DIMS)
    rest = vmc.rest_skeleton(DIMS)
    assert tuple(bones) == vmc.BONES
    for name, (pos, q) in bones.items():
        parent = vmc.PARENT[name]
        offset = rest[name] - (rest[parent] if parent else 0.0)
        np.testing.assert_allclose(pos, offset, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(q, [0, 0, 0, 1], atol=1e-12, err_msg=name)
    # The VRM T-pose: facing +z, left arm along -x, feet pointing +z, floor at y = 0.
    assert rest["LeftHand"][0] < rest["LeftUpperArm"][0] < 0 < rest["RightUpperArm"][0]
    assert rest["LeftToeTip"][2] > rest["LeftFoot"][2] == 0.0
    assert rest["LeftFoot"][1] == pytest.approx(DIMS.ankle_height)


def test_world_to_unity_matrix() -> None:
    M = vmc.UNITY_FROM_WORLD
    np.testing.assert_array_equal(M @ np.eye(3), to_unity(np.eye(3)).T)
    assert np.linalg.det(M) == pytest.approx(-1.0)  # the handedness flip


@pytest.mark.parametrize("heading_deg", [0.0, 90.0, -135.0])
def test_heading_turns_the_hips_about_unity_y(heading_deg: float) -> None:
    th = math.radians(heading_deg)
    joints = pose_joints(standing_dofs(DIMS, xy=(0.4, -0.7), heading=th), DIMS)
    bones = vmc.vmc_bones(joints, DIMS)
    hips_pos, q = bones["Hips"]
    # Facing world (cos, sin, 0) is Unity (-sin, 0, cos); up stays up.
    forward = [-math.sin(th), 0, math.cos(th)]
    np.testing.assert_allclose(quat_rotate(q, [0, 0, 1]), forward, atol=1e-12)
    np.testing.assert_allclose(quat_rotate(q, [0, 1, 0]), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(hips_pos, to_unity(joints[JOINT_INDEX["pelvis"]]), atol=1e-12)


def test_model_poses_rebuild_exactly_with_constant_offsets_and_hinges() -> None:
    rng = np.random.default_rng(13)
    rest = vmc.rest_skeleton(DIMS)
    hinge = {"LeftLowerArm": (0, 1, 0), "RightLowerArm": (0, -1, 0),
             "LeftLowerLeg": (1, 0, 0), "RightLowerLeg": (1, 0, 0)}
    for dofs in [rest_pose_dofs(), standing_dofs(DIMS), *random_dofs(rng, 25)]:
        joints = pose_joints(dofs, DIMS)
        bones = vmc.vmc_bones(joints, DIMS)
        check_rebuilt(joints, vmc.ROOT_POSE, bones, tol=1e-9)
        for name, (pos, q) in bones.items():
            assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
            parent = vmc.PARENT[name]
            if parent is not None:  # a rigid model's bones keep the rest skeleton's offsets
                np.testing.assert_allclose(pos, rest[name] - rest[parent], atol=1e-9, err_msg=name)
        # The rigid torso is all in the Hips; the head's pitch is in the Neck (about x).
        for name in ("Spine", "Chest", "Head", "LeftHand", "RightHand"):
            np.testing.assert_allclose(bones[name][1], [0, 0, 0, 1], atol=1e-9, err_msg=name)
        assert np.linalg.norm(bones["Neck"][1][1:3]) < 1e-9
        # Elbows and knees are pure hinges about their rest axis (flex >= 0.2 rad here).
        for name, axis in hinge.items():
            qv = bones[name][1][:3]
            assert np.linalg.norm(np.cross(qv, axis)) < 1e-9, name


def test_straight_limbs_still_rebuild_and_stay_untwisted() -> None:
    rng = np.random.default_rng(7)
    for dofs in random_dofs(rng, 10, straight=True):
        joints = pose_joints(dofs, DIMS)
        bones = vmc.vmc_bones(joints, DIMS)
        check_rebuilt(joints, vmc.ROOT_POSE, bones, tol=1e-9)
        for name in ("LeftLowerArm", "RightLowerArm", "LeftLowerLeg", "RightLowerLeg"):
            np.testing.assert_allclose(bones[name][1], [0, 0, 0, 1], atol=1e-9, err_msg=name)
    # A straight arm hanging down: swung from the T-pose about the forward axis only.
    d = standing_dofs(DIMS, arm_lat=-math.pi / 2)
    d[DOF_INDEX["left_arm_flex"]] = 0.0
    q = vmc.vmc_bones(pose_joints(d, DIMS), DIMS)["LeftUpperArm"][1]
    np.testing.assert_allclose(q, [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)], atol=1e-9)


def test_walk_frames_rebuild(walk) -> None:
    frames, dims = walk
    assert len(frames) >= 8
    for joints in frames:
        bones = vmc.vmc_bones(joints, dims)
        check_rebuilt(joints, vmc.ROOT_POSE, bones, tol=1e-9)
        for _, q in bones.values():
            assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)


def test_a_nudge_moves_the_rotations_a_little() -> None:
    """Continuity: a 0.2 mm change of the joints (sd per coordinate) turns no bone by more
    than 1°, bent or straight (the straight limbs' blended plane, the module doc)."""
    rng = np.random.default_rng(3)
    for dofs in [*random_dofs(rng, 5), *random_dofs(rng, 5, straight=True)]:
        joints = pose_joints(dofs, DIMS)
        a = vmc.vmc_bones(joints, DIMS)
        b = vmc.vmc_bones(joints + rng.normal(0, 0.0002, joints.shape), DIMS)
        for name in vmc.BONES:
            angle = 2 * math.degrees(math.acos(min(1.0, abs(float(a[name][1] @ b[name][1])))))
            assert angle < 1.0, f"{name}: {angle:.2f}°"


def test_vmc_bones_checks_its_input() -> None:
    joints = pose_joints(standing_dofs(DIMS), DIMS)
    with pytest.raises(ValueError, match="expected"):
        vmc.vmc_bones(joints[:5], DIMS)
    bad = joints.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        vmc.vmc_bones(bad, DIMS)


# ------------------------------------------------------------------------- the wire
class RecordingServer:
    """A python-osc UDP server on 127.0.0.1 (a free port) that keeps every datagram and
    every message its dispatcher delivers."""

    def __init__(self) -> None:
        from pythonosc import dispatcher, osc_server

        self.messages: list[tuple[str, tuple]] = []
        self.datagrams: list[bytes] = []
        disp = dispatcher.Dispatcher()
        disp.set_default_handler(lambda address, *args: self.messages.append((address, args)))
        outer = self

        class Server(osc_server.BlockingOSCUDPServer):
            def verify_request(self, request, client_address):
                outer.datagrams.append(bytes(request[0]))
                return super().verify_request(request, client_address)

        self.server = Server(("127.0.0.1", 0), disp)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(
            target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )
        self.thread.start()

    def wait_for(self, n_ts: int, timeout: float = 5.0) -> None:
        end = time.monotonic() + timeout
        while sum(a == "/VMC/Ext/T" for a, _ in self.messages) < n_ts and time.monotonic() < end:
            time.sleep(0.01)

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(timeout=2.0)


def split_frames(messages):
    """Messages grouped per frame (each bundle ends with /VMC/Ext/T)."""
    frames, current = [], []
    for address, args in messages:
        current.append((address, args))
        if address == "/VMC/Ext/T":
            frames.append(current)
            current = []
    return frames


def osc_strings(dgram: bytes) -> tuple[str, str]:
    """(address, type tag string) of one OSC message datagram."""
    def string_at(i):
        j = dgram.index(b"\0", i)
        return dgram[i:j].decode(), (j + 4) & ~3
    address, i = string_at(0)
    tags, _ = string_at(i)
    return address, tags


def bundle_messages(dgram: bytes) -> list[bytes]:
    assert dgram.startswith(b"#bundle\0")
    out, i = [], 16
    while i < len(dgram):
        (size,) = struct.unpack(">i", dgram[i : i + 4])
        out.append(dgram[i + 4 : i + 4 + size])
        i += 4 + size
    return out


@pytest.fixture
def receiver():
    server = RecordingServer()
    yield server
    server.close()


def test_sender_to_a_python_osc_receiver_rebuilds_the_pose(receiver, walk) -> None:
    walk_frames, walk_dims = walk
    rng = np.random.default_rng(5)
    model = [pose_joints(d, DIMS) for d in (rest_pose_dofs(), *random_dofs(rng, 4))]
    poses = [(j, DIMS) for j in model] + [(j, walk_dims) for j in walk_frames[:4]]
    times = [0.5 + i / 30.0 for i in range(len(poses))]
    for (joints, dims), t in zip(poses, times, strict=True):
        sender = vmc.VmcSender("127.0.0.1", receiver.port, dims)
        sender.send(Pose(frame=0, t_us=0, dofs=np.zeros(23), joints=joints), t)
        sender.close()
        assert sender.sent == 1 and sender.errors == 0
    receiver.wait_for(len(poses))

    frames = split_frames(receiver.messages)
    assert len(frames) == len(poses)
    for ((joints, _), t), msgs in zip(zip(poses, times, strict=True), frames, strict=True):
        addresses = [a for a, _ in msgs]
        n = len(vmc.BONES)
        tail = ["/VMC/Ext/OK", "/VMC/Ext/T"]
        assert addresses == ["/VMC/Ext/Root/Pos"] + ["/VMC/Ext/Bone/Pos"] * n + tail
        root_args = msgs[0][1]
        assert root_args[0] == "root"
        bones = {}
        for _, args in msgs[1 : 1 + n]:
            name, *vals = args
            assert name in UNITY_PARENT
            assert len(vals) == 7 and all(isinstance(v, float) for v in vals)
            q = np.array(vals[3:])
            assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-6)
            bones[name] = (vals[:3], q)
        assert tuple(bones) == vmc.BONES
        assert msgs[-2][1] == (1,)
        assert msgs[-1][1][0] == pytest.approx(t, rel=1e-6)
        check_rebuilt(joints, (root_args[1:4], root_args[4:8]), bones, tol=1e-5)

    # The exact OSC types: string then 7 float32 for the transforms, int for OK, float for T.
    assert len(receiver.datagrams) == len(poses)
    for dgram in receiver.datagrams:
        tags = {osc_strings(msg) for msg in bundle_messages(dgram)}
        assert tags == {("/VMC/Ext/Root/Pos", ",sfffffff"), ("/VMC/Ext/Bone/Pos", ",sfffffff"),
                        ("/VMC/Ext/OK", ",i"), ("/VMC/Ext/T", ",f")}
        assert len(dgram) < 1500  # one Ethernet MTU: no IP fragmentation


def test_a_pose_with_nan_sends_not_loaded_and_no_bones(receiver) -> None:
    joints = pose_joints(standing_dofs(DIMS), DIMS)
    joints[JOINTS.index("left_wrist")] = np.nan
    with vmc.VmcSender("127.0.0.1", receiver.port, DIMS) as sender:
        sender.send(Pose(frame=1, t_us=0, dofs=np.zeros(23), joints=joints), 2.0)
    receiver.wait_for(1)
    assert [a for a, _ in receiver.messages] == ["/VMC/Ext/OK", "/VMC/Ext/T"]
    assert receiver.messages[0][1] == (0,)


def test_network_errors_are_counted_not_raised(monkeypatch) -> None:
    sender = vmc.VmcSender("127.0.0.1", 9, DIMS)

    def fail(_packet):
        raise OSError(101, "Network is unreachable")

    monkeypatch.setattr(sender._client, "send", fail)
    joints = pose_joints(standing_dofs(DIMS), DIMS)
    sender.send(Pose(frame=0, t_us=0, dofs=np.zeros(23), joints=joints), 0.0)
    assert (sender.sent, sender.errors) == (0, 1) and "unreachable" in sender.last_error
    sender.close()
    sender.close()


def test_an_unknown_host_is_an_input_error(monkeypatch) -> None:
    import socket

    def no_such_host(*_args, **_kwargs):
        raise socket.gaierror(-2, "Name or service not known")

    monkeypatch.setattr(socket, "getaddrinfo", no_such_host)
    with pytest.raises(InputError) as info:
        vmc.VmcSender("no-such-host.invalid", 39539, DIMS)
    assert info.value.where == "--vmc"


# ---------------------------------------------------------------- parse_host_port
@pytest.mark.parametrize(("text", "expected"), [
    ("127.0.0.1:39539", ("127.0.0.1", 39539)),
    ("localhost:9000", ("localhost", 9000)),
    (" 192.168.1.20:39540 ", ("192.168.1.20", 39540)),
    ("[::1]:39539", ("::1", 39539)),
    ("studio-pc.local:1", ("studio-pc.local", 1)),
])
def test_parse_host_port(text: str, expected: tuple[str, int]) -> None:
    assert vmc.parse_host_port(text) == expected


@pytest.mark.parametrize(("text", "says"), [
    ("", "HOST:PORT"),
    ("127.0.0.1", "HOST:PORT"),
    ("127.0.0.1:", "number"),
    (":39539", "no host"),
    ("host:abc", "number"),
    ("host:-5", "number"),
    ("host:0", "1..65535"),
    ("host:70000", "1..65535"),
    ("::1:39539", "brackets"),
    ("[::1]39539", "HOST:PORT"),
    ("[::1", "HOST:PORT"),
])
def test_parse_host_port_errors(text: str, says: str) -> None:
    with pytest.raises(InputError) as info:
        vmc.parse_host_port(text)
    assert info.value.where == "--vmc"
    assert says in info.value.problem


def test_degenerate_joints_give_finite_unit_rotations_and_exact_positions() -> None:
    rng = np.random.default_rng(11)
    cases = [np.zeros((len(JOINTS), 3))]
    for k in range(40):
        j = rng.normal(0.0, 0.5, (len(JOINTS), 3))
        if k % 2:
            j[rng.integers(0, len(JOINTS), 6)] = j[0]  # coincident joints: zero-length bones
        cases.append(j)
    for joints in cases:
        bones = vmc.vmc_bones(joints, DIMS)
        for name, (pos, q) in bones.items():
            assert np.all(np.isfinite(pos)) and np.all(np.isfinite(q)), name
            assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12), name
        P, _ = rebuild(vmc.ROOT_POSE, bones)
        for bone, joint in BONE_JOINT.items():
            np.testing.assert_allclose(to_world(P[bone]), joints[JOINT_INDEX[joint]], atol=1e-9)
