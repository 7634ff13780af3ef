#!/usr/bin/python3
"""Plays a recording's stereo images and IMU as the VI-sensor driver publishes them, for the
live tests of gaze's own perception (rospy, /usr/bin/python3).

Topics: /cam0/image_raw and /cam1/image_raw (sensor_msgs/Image, mono8, the two images of a
frame with one stamp, as the driver's hardware trigger gives them) at --camera-rate, and
/imu0 (sensor_msgs/Imu) at --imu-rate, every stamp the publisher's wall clock now.

Input (--frames FILE, written by the test from a gaze recording): a header of 3 little-endian
u32 (frame count, width, height), then per frame the left and the right image (width x height
bytes each, row-major). --imu FILE: per sample 6 little-endian f64 (gyro x y z rad/s, specific
force x y z m/s^2); samples are published in a loop. The frames loop too.

Faults on purpose:
  --drop-right K[,K...]  frame K's right image is not published (its left one is)
  --burst K:N            at frame K, N frames are published back to back with no wait
                         (far faster than the camera's rate), then the rate resumes
--wait-subscribers N: do not stream until every publisher has N subscribers.
--ready-file PATH: written when streaming starts. On exit a line "published {json}" is printed:
per topic, how many messages were handed to rospy, and the frames dropped or bursted.
"""
import argparse, struct, time

import rospy
from sensor_msgs.msg import Image, Imu

from streaming import publish_until, start_when_subscribed


def read_frames(path):
    with open(path, "rb") as f:
        count, width, height = struct.unpack("<3I", f.read(12))
        size = width * height
        frames = []
        for _ in range(count):
            left = f.read(size)
            right = f.read(size)
            if len(left) != size or len(right) != size:
                raise SystemExit("%s: truncated" % path)
            frames.append((left, right))
    return width, height, frames


def read_imu(path):
    with open(path, "rb") as f:
        data = f.read()
    return [struct.unpack_from("<6d", data, 48 * k) for k in range(len(data) // 48)]


def stamp_now():
    now_ns = time.time_ns()
    return rospy.Time(now_ns // 1_000_000_000, now_ns % 1_000_000_000)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", required=True)
    ap.add_argument("--imu", required=True)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--camera-rate", type=float, default=20.0)
    ap.add_argument("--imu-rate", type=float, default=200.0)
    ap.add_argument("--drop-right", default="")
    ap.add_argument("--burst", default="")
    ap.add_argument("--wait-subscribers", type=int, default=0)
    ap.add_argument("--wait-timeout", type=float, default=20.0)
    ap.add_argument("--ready-file")
    ap.add_argument("--name", default="camera_stream")
    args = ap.parse_args(rospy.myargv()[1:])
    width, height, frames = read_frames(args.frames)
    imu_samples = read_imu(args.imu)
    drop_right = {int(k) for k in args.drop_right.split(",") if k}
    burst_at, burst_n = (int(v) for v in args.burst.split(":")) if args.burst else (-1, 0)

    rospy.init_node(args.name, disable_signals=True)
    # Queues that hold seconds: what was handed to rospy is what was sent.
    cams = [rospy.Publisher("/cam0/image_raw", Image, queue_size=100),
            rospy.Publisher("/cam1/image_raw", Image, queue_size=100)]
    pub_imu = rospy.Publisher("/imu0", Imu, queue_size=2000)
    pubs = cams + [pub_imu]
    start_when_subscribed(pubs, args.wait_subscribers, args.wait_timeout, args.ready_file)

    t_end = time.monotonic() + args.duration
    published = {"/cam0/image_raw": 0, "/cam1/image_raw": 0, "/imu0": 0,
                 "dropped right": 0, "burst": 0}
    frame_index = [0]

    def pair():
        k = frame_index[0]
        frame_index[0] += 1
        left, right = frames[k % len(frames)]
        stamp = stamp_now()
        for cam, data in enumerate((left, right)):
            if cam == 1 and k in drop_right:
                published["dropped right"] += 1
                continue
            m = Image()
            m.header.stamp = stamp
            m.header.frame_id = "cam%d" % cam
            m.height, m.width, m.encoding, m.is_bigendian, m.step = height, width, "mono8", 0, width
            m.data = data
            cams[cam].publish(m)
            published["/cam%d/image_raw" % cam] += 1
        return k

    def camera(n):
        k = pair()
        if k == burst_at:
            for _ in range(burst_n - 1):
                pair()
                published["burst"] += 1

    def imu(n):
        w = imu_samples[n % len(imu_samples)]
        m = Imu()
        m.header.stamp = stamp_now()
        m.header.frame_id = "imu"
        m.orientation_covariance[0] = -1.0
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = w[0:3]
        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = w[3:6]
        pub_imu.publish(m)
        published["/imu0"] += 1

    publish_until(t_end, [(args.camera_rate, camera), (args.imu_rate, imu)], published)


if __name__ == "__main__":
    main()
