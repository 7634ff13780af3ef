"""What the test publishers (camera_stream.py, rovio_stream.py) share: waiting for their
subscribers, saying they have started, and publishing on fixed-rate threads until the end,
then printing what they handed to rospy. Imported from the scripts' own directory."""
import json, os, sys, threading, time

import rospy


def start_when_subscribed(pubs, subscribers, timeout_s, ready_file):
    """Waits until every publisher of `pubs` has `subscribers` subscribers (exit 2 after
    `timeout_s`), then writes `ready_file` (by rename: whole or absent) if one is given."""
    if subscribers > 0:
        t_wait = time.monotonic() + timeout_s
        while any(p.get_num_connections() < subscribers for p in pubs):
            if time.monotonic() > t_wait:
                print("timed out waiting for subscribers", file=sys.stderr)
                sys.exit(2)
            time.sleep(0.02)
    if ready_file:
        with open(ready_file + ".tmp", "w") as f:
            f.write(str(os.getpid()))
        os.rename(ready_file + ".tmp", ready_file)


def periodic(rate, t_end, body):
    """Calls body(n) at `rate` Hz on an absolute schedule (no drift) until t_end."""
    period, n = 1.0 / rate, 0
    t_next = time.monotonic()
    while not rospy.is_shutdown() and time.monotonic() < t_end:
        body(n)
        n += 1
        t_next += period
        delay = t_next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -1.0:  # far behind (machine stalled): do not burst a whole second
            t_next = time.monotonic()


def publish_until(t_end, streams, published):
    """Runs each (rate, body) of `streams` on a thread of its own with [`periodic`] until
    t_end, then prints the line "published {json}" of the counts and shuts rospy down."""
    threads = [threading.Thread(target=periodic, args=(rate, t_end, body))
               for rate, body in streams]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    print("published " + json.dumps(published), flush=True)
    rospy.signal_shutdown("done")
