"""quad_common.cdr against two independent CDR implementations: rclpy's serializer (the C typesupport of
rmw_fastrtps, what goes on the wire) and rosbags' (pure Python, with big-endian too). Every frame-id length
0..24 is tried, since the string's length sets the padding before the first float64."""
from __future__ import annotations

import math
import random

import numpy as np
import pytest
from geometry_msgs.msg import (PoseStamped, QuaternionStamped, TwistStamped, Vector3Stamped, WrenchStamped)
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from quad_common import cdr

TS = get_typestore(Stores.ROS2_JAZZY)
RNG = random.Random(20261222)
FRAMES = ["", "w", "world", "quad/base_link", "body_frd", "äöü-frame", "x" * 24] + ["f" * n for n in range(1, 25)]


def _vals(n):
    return tuple(RNG.uniform(-1e3, 1e3) for _ in range(n))


def _stamp():
    return RNG.randint(-2 ** 31, 2 ** 31 - 1), RNG.randint(0, 999_999_999)


def _header(msg, sec, ns, frame):
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, ns, frame


def same_wire(mine: bytes, theirs: bytes) -> bool:
    """Equal but for the padding before the first float64: Fast CDR leaves padding bytes unset (seen: 0x0e)."""
    if len(mine) != len(theirs):
        return False
    n = int.from_bytes(theirs[12:16], "little")
    lo = 16 + n
    hi = lo + (-(lo - 4) % 8)
    return mine[:lo] == theirs[:lo] and mine[hi:] == theirs[hi:] and mine[lo:hi] == b"\0" * (hi - lo)


@pytest.mark.parametrize("frame", FRAMES)
def test_pose_stamped_both_ways_against_rclpy(frame):
    sec, ns = _stamp()
    p, q = _vals(3), _vals(4)
    m = PoseStamped()
    _header(m, sec, ns, frame)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = p
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = q
    wire = serialize_message(m)
    assert cdr.decode_pose_stamped(wire) == (sec, ns, frame, p, q)
    assert same_wire(cdr.encode_stamped(sec, ns, frame, p + q), wire)


@pytest.mark.parametrize("frame", FRAMES)
def test_twist_and_wrench_against_rclpy(frame):
    sec, ns = _stamp()
    a, b = _vals(3), _vals(3)
    t = TwistStamped()
    _header(t, sec, ns, frame)
    t.twist.linear.x, t.twist.linear.y, t.twist.linear.z = a
    t.twist.angular.x, t.twist.angular.y, t.twist.angular.z = b
    assert cdr.decode_twist_stamped(serialize_message(t)) == (sec, ns, frame, a, b)
    assert same_wire(cdr.encode_stamped(sec, ns, frame, a + b), serialize_message(t))
    w = deserialize_message(cdr.encode_stamped(sec, ns, frame, a + b), WrenchStamped)
    assert (w.header.stamp.sec, w.header.stamp.nanosec, w.header.frame_id) == (sec, ns, frame)
    assert (w.wrench.force.x, w.wrench.force.y, w.wrench.force.z) == a
    assert (w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z) == b
    assert cdr.decode_wrench_stamped(serialize_message(w)) == (sec, ns, frame, a, b)


@pytest.mark.parametrize("frame", FRAMES[:8])
def test_vector3_quaternion_clock_against_rclpy(frame):
    sec, ns = _stamp()
    v, q = _vals(3), _vals(4)
    m = Vector3Stamped()
    _header(m, sec, ns, frame)
    m.vector.x, m.vector.y, m.vector.z = v
    assert same_wire(cdr.encode_stamped(sec, ns, frame, v), serialize_message(m))
    k = QuaternionStamped()
    _header(k, sec, ns, frame)
    k.quaternion.x, k.quaternion.y, k.quaternion.z, k.quaternion.w = q
    assert same_wire(cdr.encode_stamped(sec, ns, frame, q), serialize_message(k))
    c = Clock()
    c.clock.sec, c.clock.nanosec = sec, ns
    assert cdr.encode_clock(sec, ns) == serialize_message(c)


def _odometry(sec, ns, frame, child, p, q, lin, ang, cov=None):
    m = Odometry()
    _header(m, sec, ns, frame)
    m.child_frame_id = child
    m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = p
    o = m.pose.pose.orientation
    o.x, o.y, o.z, o.w = q
    m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z = lin
    m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z = ang
    if cov is not None:
        m.pose.covariance, m.twist.covariance = cov
    return m


@pytest.mark.parametrize("frame", FRAMES[::3])
@pytest.mark.parametrize("child", ["", "a", "quad/base_link", "cccccc"])
def test_odometry_both_ways_against_rclpy(frame, child):
    """Both strings' lengths set the padding before the pose; the covariances are skipped, not assumed zero."""
    sec, ns = _stamp()
    p, q, lin, ang = _vals(3), _vals(4), _vals(3), _vals(3)
    cov = ([RNG.uniform(-1, 1) for _ in range(36)], [RNG.uniform(-1, 1) for _ in range(36)])
    wire = bytes(serialize_message(_odometry(sec, ns, frame, child, p, q, lin, ang, cov)))
    assert cdr.decode_odometry(wire) == (sec, ns, frame, child, p, q, lin, ang)
    mine = cdr.encode_odometry(cdr.with_stamp(cdr.odometry_prefix(0, 0, frame, child), sec, ns), p, q, lin, ang)
    assert len(mine) == len(wire)
    back = deserialize_message(mine, Odometry)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id, back.child_frame_id) == \
        (sec, ns, frame, child)
    b = back.pose.pose
    assert (b.position.x, b.position.y, b.position.z, b.orientation.x, b.orientation.y, b.orientation.z,
            b.orientation.w) == p + q
    t = back.twist.twist
    assert (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z) == lin + ang
    assert list(back.pose.covariance) == [0.0] * 36 and list(back.twist.covariance) == [0.0] * 36


@pytest.mark.parametrize("n_names, n_pos, n_vel, n_eff", [(0, 0, 0, 0), (4, 0, 0, 4), (1, 1, 1, 1), (3, 3, 0, 3),
                                                          (2, 0, 2, 0), (5, 5, 5, 5), (4, 4, 4, 0)])
@pytest.mark.parametrize("frame", ["", "w", "abc", "world", "quad/base_link"])
def test_joint_state_both_ways_against_rclpy(n_names, n_pos, n_vel, n_eff, frame):
    """Every count's parity moves the padding of the next float64 sequence (none before an empty one)."""
    sec, ns = _stamp()
    names = tuple("m" * RNG.randint(0, 9) for _ in range(n_names))
    pos, vel, eff = _vals(n_pos), _vals(n_vel), _vals(n_eff)
    m = JointState(name=list(names), position=list(pos), velocity=list(vel), effort=list(eff))
    _header(m, sec, ns, frame)
    wire = bytes(serialize_message(m))
    assert cdr.decode_joint_state(wire) == (sec, ns, frame, names, pos, vel, eff)
    mine = cdr.encode_joint_state(sec, ns, frame, names, pos, vel, eff)
    # rclpy's buffer ends with up to 8 bytes past the message (its size is a bound, not the length): the
    # exact bytes come from rosbags (zero padding, as ours)
    T = TS.types
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns), frame_id=frame)
    theirs = T["sensor_msgs/msg/JointState"](header=hdr, name=list(names), position=np.array(pos, dtype=np.float64),
                                              velocity=np.array(vel, dtype=np.float64),
                                              effort=np.array(eff, dtype=np.float64))
    assert mine == bytes(TS.serialize_cdr(theirs, "sensor_msgs/msg/JointState"))
    back = deserialize_message(mine, JointState)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (sec, ns, frame)
    assert (tuple(back.name), tuple(back.position), tuple(back.velocity), tuple(back.effort)) == (names, pos, vel, eff)


@pytest.mark.parametrize("little", [True, False], ids=["le", "be"])
def test_odometry_and_joint_state_against_rosbags(little):
    T = TS.types
    for frame, child in (("world", "quad/base_link"), ("", "ab"), ("abcdefg", "")):
        sec, ns = _stamp()
        p, q, lin, ang = _vals(3), _vals(4), _vals(3), _vals(3)
        hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns), frame_id=frame)
        v3 = T["geometry_msgs/msg/Vector3"]
        odom = T["nav_msgs/msg/Odometry"](header=hdr, child_frame_id=child, pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                             orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])),
            covariance=np.arange(36, dtype=np.float64)), twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=v3(x=lin[0], y=lin[1], z=lin[2]), angular=v3(x=ang[0], y=ang[1], z=ang[2])),
            covariance=np.arange(36, dtype=np.float64)))
        wire = bytes(TS.serialize_cdr(odom, "nav_msgs/msg/Odometry", little_endian=little))
        assert cdr.decode_odometry(wire) == (sec, ns, frame, child, p, q, lin, ang)
        js = T["sensor_msgs/msg/JointState"](header=hdr, name=["motor1", "m2", "m"], position=np.array([], dtype=np.float64),
                                             velocity=np.array(lin), effort=np.array(ang))
        wire = bytes(TS.serialize_cdr(js, "sensor_msgs/msg/JointState", little_endian=little))
        assert cdr.decode_joint_state(wire) == (sec, ns, frame, ("motor1", "m2", "m"), (), lin, ang)


def _good_joint_state():
    """Exact bytes (rclpy's end with slack, see above): the names' count at byte 24 (after 'world')."""
    return cdr.encode_joint_state(1, 2, "world", ("motor1", "motor2"), (), (), (1.0, 2.0))


@pytest.mark.parametrize("damage, why", [
    (lambda b: b[:-1], "2 float64 .* buffer ends"),
    (lambda b: b[:24], "count of names"),
    (lambda b: b[:24] + (10 ** 6).to_bytes(4, "little") + b[28:], "1000000 names .* more than"),
    (lambda b: b[:24] + (3).to_bytes(4, "little") + b[28:], "string of length|no terminating NUL|count of"),
])
def test_damaged_joint_states_are_refused_with_the_reason(damage, why):
    assert cdr.decode_joint_state(_good_joint_state())[3] == ("motor1", "motor2")
    with pytest.raises(cdr.CdrError, match=why):
        cdr.decode_joint_state(damage(_good_joint_state()))


def test_prefix_and_stamp_patch_match_a_full_encode():
    pre = cdr.header_prefix(0, 0, "quad/base_link")
    for _ in range(20):
        sec, ns = _stamp()
        v = _vals(6)
        assert cdr.encode_stamped_prefixed(cdr.with_stamp(pre, sec, ns), v) == cdr.encode_stamped(sec, ns, "quad/base_link", v)


@pytest.mark.parametrize("little", [True, False], ids=["le", "be"])
@pytest.mark.parametrize("frame", ["", "world", "abcde", "quad/base_link"])
def test_decode_against_rosbags_in_both_byte_orders(little, frame):
    sec, ns = _stamp()
    p, q = _vals(3), _vals(4)
    T = TS.types
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns), frame_id=frame)
    pose = T["geometry_msgs/msg/PoseStamped"](header=hdr, pose=T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
        orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))
    wire = bytes(TS.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped", little_endian=little))
    assert cdr.decode_pose_stamped(wire) == (sec, ns, frame, p, q)
    v3 = T["geometry_msgs/msg/Vector3"]
    tw = T["geometry_msgs/msg/TwistStamped"](header=hdr, twist=T["geometry_msgs/msg/Twist"](
        linear=v3(x=p[0], y=p[1], z=p[2]), angular=v3(x=q[0], y=q[1], z=q[2])))
    wire = bytes(TS.serialize_cdr(tw, "geometry_msgs/msg/TwistStamped", little_endian=little))
    assert cdr.decode_twist_stamped(wire) == (sec, ns, frame, p, q[:3])
    if little:
        mine = cdr.encode_stamped(sec, ns, frame, p + q)
        back = TS.deserialize_cdr(mine, "geometry_msgs/msg/PoseStamped")
        assert (back.header.stamp.sec, back.header.frame_id, back.pose.orientation.w) == (sec, frame, q[3])


def test_non_finite_values_pass_through_for_the_boundary_to_judge():
    m = PoseStamped()
    m.pose.position.x = math.nan
    m.pose.orientation.w = math.inf
    _, _, _, p, q = cdr.decode_pose_stamped(serialize_message(m))
    assert math.isnan(p[0]) and q[3] == math.inf


def _good():
    m = PoseStamped()
    _header(m, 1, 2, "world")
    return bytes(serialize_message(m))


@pytest.mark.parametrize("damage, why", [
    (lambda b: b[:0], "shorter than a header"),
    (lambda b: b[:15], "shorter than a header"),
    (lambda b: b[:40], "buffer ends"),
    (lambda b: b[:-1], "buffer ends"),
    (lambda b: b"\x00\x07" + b[2:], "representation identifier 0007"),
    (lambda b: b"\x00\x01\x00\x00" + b[4:12] + (5000).to_bytes(4, "little") + b[16:], "length 5000"),
    (lambda b: b"\x00\x01\x00\x00" + b[4:12] + (0).to_bytes(4, "little") + b[16:], "length 0"),
    (lambda b: b[:21] + b"X" + b[22:], "no terminating NUL"),
    (lambda b: b[:16] + b"\xff\xfe" + b[18:], "not UTF-8"),
])
def test_damaged_buffers_are_refused_with_the_reason(damage, why):
    with pytest.raises(cdr.CdrError, match=why):
        cdr.decode_pose_stamped(damage(_good()))


def test_random_bytes_never_escape_as_another_exception():
    for n in range(2000):
        buf = bytes(RNG.getrandbits(8) for _ in range(RNG.randint(0, 90)))
        if n % 2:
            buf = b"\x00\x01\x00\x00" + buf
        try:
            cdr.decode_pose_stamped(buf)
        except cdr.CdrError:
            pass
        for decode in (cdr.decode_twist_stamped, cdr.decode_odometry, cdr.decode_joint_state):
            try:
                decode(buf)
            except cdr.CdrError:
                pass
