#!/usr/bin/python3
"""Plays a ROVIO-like stream for the bridge's integration tests (rospy, /usr/bin/python3).

Topics: /imu0 (sensor_msgs/Imu, 200 Hz), /cam0/image_raw and /cam1/image_raw (mono8
752x480, 20 Hz), /rovio/odometry (nav_msgs/Odometry, frame "world", child "imu", 20 Hz) and
/rovio/pcl (sensor_msgs/PointCloud2 in ROVIO's exact layout, 20 Hz).

The feature cloud is deterministic in its frame counter k (t = k / rovio_rate):
  25 slots; slot s is empty (id -1, NaN in every other field, as ROVIO writes it) when
  s % 5 == 4, else valid with index j (0..19 over valid slots):
    id = 100 + s, camId = 0 for j < 16 else 1, status = 4 (TRACKED), rgb = 0xffffff
    azimuth   = -0.2 + drift * t + 0.02 * ((j % 4) - 1.5)       rad, + is image right
    elevation = 0.02 * ((j // 4) % 4 - 1.5)                      rad, + is image down
    bearing (camera frame, z forward) = normalize(tan(az), tan(el), 1)
    d = 2.0 + 0.1 * (j % 5)                                       m
    x, y, z (IMU frame) = d * bearing + (0.05 if camId == 0 else -0.05, 0, 0)
    c_00 = c_11 = c_22 = 0.01, c_01 = c_02 = c_12 = 0, c_d = 0.04
  so the cluster's bearing drifts to the right at `drift` rad/s.
Odometry: world_from_imu = yaw 0.1 t about z, position (0.1 t, 0, 0); twist in the IMU frame.

--seq-in-stamp: rospy overwrites header.seq, so each topic's counter n goes into the stamp:
  stamp_ns = floor(now_ns / 1000) * 1000 + n % 1000 (the stamp stays within 1 us of now).
--wait-subscribers N: do not stream until every publisher has N subscribers.
--bad-clouds N: N of the clouds (frames 10, 30, 50, ...) lack the fields from "d" on, so that a
  decoder must reject them: messages lost on the way, deterministically.
--ready-file PATH: written when streaming starts. On exit a line "published {json}" is printed:
  per topic, how many messages were handed to rospy ("/rovio/pcl" includes the bad clouds,
  which are also counted under "/rovio/pcl bad").

rospy drops a publisher's oldest message silently when its queue is full (a loaded machine,
a slow subscriber): the queues hold 10 s of IMU and 3 s of images, so that what was handed to
rospy is what was sent, and a test can count what arrived against it.
"""
import argparse, math, struct, time

import rospy
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Image, Imu, PointCloud2, PointField

from streaming import publish_until, start_when_subscribed

NAMES = ["id", "camId", "rgb", "status", "x", "y", "z", "b_x", "b_y", "b_z", "d",
         "c_00", "c_01", "c_02", "c_11", "c_12", "c_22", "c_d"]
TYPES = {"id": PointField.INT32, "camId": PointField.INT32,
         "rgb": PointField.UINT32, "status": PointField.UINT32}
FIELDS = [PointField(name=n, offset=4 * i, datatype=TYPES.get(n, PointField.FLOAT32), count=1)
          for i, n in enumerate(NAMES)]
SLOTS = 25
NAN = struct.pack("<f", float("nan"))


def features(k, rate, drift):
    """The valid features of cloud frame k: list of (slot, id, cam, bearing, d, xyz)."""
    t = k / rate
    out, j = [], 0
    for s in range(SLOTS):
        if s % 5 == 4:
            continue
        az = -0.2 + drift * t + 0.02 * ((j % 4) - 1.5)
        el = 0.02 * ((j // 4) % 4 - 1.5)
        b = (math.tan(az), math.tan(el), 1.0)
        n = math.sqrt(sum(c * c for c in b))
        b = tuple(c / n for c in b)
        d = 2.0 + 0.1 * (j % 5)
        cam = 0 if j < 16 else 1
        off = 0.05 if cam == 0 else -0.05
        xyz = (d * b[0] + off, d * b[1], d * b[2])
        out.append((s, 100 + s, cam, b, d, xyz))
        j += 1
    return out


def cloud_bytes(k, rate, drift):
    by_slot = {f[0]: f for f in features(k, rate, drift)}
    buf = bytearray()
    for s in range(SLOTS):
        f = by_slot.get(s)
        if f is None:
            buf += struct.pack("<i", -1) + NAN * 17
        else:
            _, fid, cam, b, d, xyz = f
            buf += struct.pack("<iiII", fid, cam, 0xFFFFFF, 4)
            buf += struct.pack("<" + "f" * 14, xyz[0], xyz[1], xyz[2], b[0], b[1], b[2], d,
                               0.01, 0.0, 0.0, 0.01, 0.0, 0.01, 0.04)
    return bytes(buf)


class Stamper:
    def __init__(self, seq_in_stamp):
        self.seq_in_stamp = seq_in_stamp

    def stamp(self, n):
        now_ns = time.time_ns()
        if self.seq_in_stamp:
            now_ns = now_ns // 1000 * 1000 + n % 1000
        return rospy.Time(now_ns // 1_000_000_000, now_ns % 1_000_000_000)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--imu-rate", type=float, default=200.0)
    ap.add_argument("--camera-rate", type=float, default=20.0)
    ap.add_argument("--rovio-rate", type=float, default=20.0)
    ap.add_argument("--drift", type=float, default=0.05, help="bearing drift, rad/s")
    ap.add_argument("--no-images", action="store_true")
    ap.add_argument("--seq-in-stamp", action="store_true")
    ap.add_argument("--bad-clouds", type=int, default=0)
    ap.add_argument("--wait-subscribers", type=int, default=0)
    ap.add_argument("--wait-timeout", type=float, default=20.0)
    ap.add_argument("--ready-file")
    ap.add_argument("--name", default="rovio_stream")
    args = ap.parse_args(rospy.myargv()[1:])

    rospy.init_node(args.name, disable_signals=True)
    stamper = Stamper(args.seq_in_stamp)
    pub_imu = rospy.Publisher("/imu0", Imu, queue_size=2000)
    pub_odom = rospy.Publisher("/rovio/odometry", Odometry, queue_size=200)
    pub_pcl = rospy.Publisher("/rovio/pcl", PointCloud2, queue_size=200)
    pubs = [pub_imu, pub_odom, pub_pcl]
    cams = []
    if not args.no_images:
        cams = [rospy.Publisher("/cam0/image_raw", Image, queue_size=60),
                rospy.Publisher("/cam1/image_raw", Image, queue_size=60)]
        pubs += cams

    start_when_subscribed(pubs, args.wait_subscribers, args.wait_timeout, args.ready_file)

    t_end = time.monotonic() + args.duration
    published = {"/imu0": 0, "/rovio/odometry": 0, "/rovio/pcl": 0, "/rovio/pcl bad": 0}

    def imu(n):
        m = Imu()
        m.header.stamp = stamper.stamp(n)
        m.header.frame_id = "imu"
        m.orientation_covariance[0] = -1.0  # no orientation estimate
        m.angular_velocity.z = 0.1
        m.linear_acceleration.z = 9.81
        pub_imu.publish(m)
        published["/imu0"] += 1

    def rovio(n):
        t = n / args.rovio_rate
        stamp = stamper.stamp(n)
        o = Odometry()
        o.header.stamp = stamp
        o.header.frame_id = "world"
        o.child_frame_id = "imu"
        o.pose.pose.position.x = 0.1 * t
        o.pose.pose.orientation.z = math.sin(0.05 * t)
        o.pose.pose.orientation.w = math.cos(0.05 * t)
        o.twist.twist.linear.x = 0.1
        o.twist.twist.angular.z = 0.1
        pub_odom.publish(o)
        published["/rovio/odometry"] += 1
        c = PointCloud2()
        c.header.stamp = stamp
        c.header.frame_id = "imu"
        c.height, c.width = 1, SLOTS
        c.fields = FIELDS
        bad = n % 20 == 10 and published["/rovio/pcl bad"] < args.bad_clouds
        if bad:
            c.fields = FIELDS[:NAMES.index("d")]
        c.is_bigendian = False
        c.point_step = 72
        c.row_step = 72 * SLOTS
        c.data = cloud_bytes(n, args.rovio_rate, args.drift)
        c.is_dense = False
        pub_pcl.publish(c)
        published["/rovio/pcl"] += 1
        if bad:
            published["/rovio/pcl bad"] += 1

    pixels = bytearray(range(256)) * (752 * 480 // 256)

    def camera(n):
        stamp = stamper.stamp(n)
        pixels[0] = n % 256
        data = bytes(pixels)
        for cam, pub in enumerate(cams):
            m = Image()
            m.header.stamp = stamp
            m.header.frame_id = "cam%d" % cam
            m.height, m.width, m.encoding, m.is_bigendian, m.step = 480, 752, "mono8", 0, 752
            m.data = data
            pub.publish(m)
            name = "/cam%d/image_raw" % cam
            published[name] = published.get(name, 0) + 1

    streams = [(args.imu_rate, imu), (args.rovio_rate, rovio)]
    if cams:
        streams.append((args.camera_rate, camera))
    publish_until(t_end, streams, published)


if __name__ == "__main__":
    main()
