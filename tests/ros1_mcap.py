#!/usr/bin/env python3
"""Writes a gaze recording's stereo images and IMU samples as an MCAP file converted from a
ROS 1 bag holds them, for tests/reprocess.rs: channels of message encoding "ros1" with
"ros1msg" schemas, each message its ROS 1 serialisation, written by mcap-ros1-support's
Writer (the library `mcap convert`'s Python sibling) from Debian's ROS 1 message classes
(genpy, /usr/lib/python3/dist-packages). The recording is read with the reference
readers (mcap, mcap-protobuf-support), so neither side of the check is gaze's code.

Topics: /cam0/image_raw and /cam1/image_raw (sensor_msgs/Image, mono8), /imu0
(sensor_msgs/Imu), and /notes (std_msgs/String, one message: a topic gaze leaves out).
Stamps and log times: the recording's run-clock ns plus --epoch-ns (a ROS wall clock), so
the converted file's times are a real bag's.

Usage: ros1_mcap.py GAZE.mcap OUT.mcap [--epoch-ns N] [--drop-right K]
  --drop-right K: frame K's right image is left out (its left one is kept).
Prints one JSON line: {"frames": n, "imu": n, "dropped_right": n}.
"""
import argparse
import json
import sys

# Debian's ROS 1 messages, after the virtualenv's packages.
sys.path.append("/usr/lib/python3/dist-packages")

import genpy  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402
from mcap_ros1.writer import Writer  # noqa: E402
from sensor_msgs.msg import Image, Imu  # noqa: E402
from std_msgs.msg import String  # noqa: E402


def ros_time(ns):
    return genpy.Time(ns // 1_000_000_000, ns % 1_000_000_000)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--epoch-ns", type=int, default=1_403_715_273_000_000_000)
    ap.add_argument("--drop-right", type=int, default=-1)
    args = ap.parse_args()
    counts = {"frames": 0, "imu": 0, "dropped_right": 0}
    frame_of = {}
    factory, decoders = DecoderFactory(), {}
    with open(args.input, "rb") as f, open(args.output, "wb") as out:
        reader = make_reader(f)
        writer = Writer(out)
        writer.write_message("/notes", String(data="a topic gaze does not read"),
                             log_time=args.epoch_ns, publish_time=args.epoch_ns)
        for schema, channel, message in reader.iter_messages(
                topics=["/cam0/image_raw", "/cam1/image_raw", "/imu0"]):
            log_time = args.epoch_ns + message.log_time
            if channel.topic == "/imu0":
                sample = json.loads(message.data)
                m = Imu()
                stamp = sample["header"]["stamp"]
                m.header.stamp = ros_time(args.epoch_ns + stamp["sec"] * 1_000_000_000 + stamp["nsec"])
                m.header.frame_id = "imu0"
                m.orientation_covariance[0] = -1.0
                w, a = sample["angular_velocity"], sample["linear_acceleration"]
                m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = w["x"], w["y"], w["z"]
                m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = a["x"], a["y"], a["z"]
                writer.write_message("/imu0", m, log_time=log_time, publish_time=log_time)
                counts["imu"] += 1
                continue
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            decoded = decoders[channel.id](message.data)
            camera = 0 if channel.topic == "/cam0/image_raw" else 1
            frame = frame_of.setdefault(message.log_time, len(frame_of))
            if camera == 1 and frame == args.drop_right:
                counts["dropped_right"] += 1
                continue
            if camera == 0:
                counts["frames"] += 1
            m = Image()
            stamp_ns = decoded.timestamp.seconds * 1_000_000_000 + decoded.timestamp.nanos
            m.header.stamp = ros_time(args.epoch_ns + stamp_ns)
            m.header.frame_id = "cam%d" % camera
            m.height, m.width = decoded.height, decoded.width
            m.encoding, m.is_bigendian, m.step = decoded.encoding, 0, decoded.step
            m.data = bytes(decoded.data)
            writer.write_message(channel.topic, m, log_time=log_time, publish_time=log_time)
        writer.finish()
    print(json.dumps(counts))


if __name__ == "__main__":
    main()
