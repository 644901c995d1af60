"""Cyclone DDS against Zenoh for the ROS 2 bridge's traffic: latency and loss at 500 Hz.

    pip install eclipse-zenoh        # only for this comparison; not a ddouble dependency
    python tools/ros2_transport_compare.py --out runs/transport_compare [--seconds 6]

The same message on both: a ``sensor_msgs/JointState`` of the A1 (12 joints), serialized
as the bridge serializes it (classic CDR, 572 bytes), its header stamp set to the
publisher's monotonic clock when it is sent.  A publisher in this process paces it at
500 Hz; a subscriber in another process notes when each arrives and decodes the stamp
(one machine, one monotonic clock).  DDS: the bridge's topic name and ROS 2's default QoS
(reliable, keep last 10).  Zenoh: a peer-to-peer session on loopback, key
``ddouble/real/joint_states``, the CDR bytes as the payload (what ``rmw_zenoh`` carries;
its liveliness tokens and key layout are not reproduced here).  Prints a table, writes
``summary.json``.
"""

from __future__ import annotations

import ddouble.numerics  # noqa: F401  (first: it pins the numerical kernels)

import argparse
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from ddouble.bench.interop_bench import paced, receive_joint_states
from ddouble.io.summary import write_summary

RATE_HZ = 500.0
DOMAIN = 44
ZENOH_KEY = "ddouble/real/joint_states"
ZENOH_ENDPOINT = "tcp/127.0.0.1:7447"


def _message(t_s: float):
    from ddouble.report import ros2
    from ddouble.robot.robots.a1 import A1

    t = ros2._types()
    sec = int(t_s)
    return t.JointState(
        header=t.Header(stamp=t.Time(sec=sec, nanosec=int((t_s - sec) * 1e9)), frame_id=""),
        name=list(A1.joint_names),
        position=[0.1 * i for i in range(12)],
        velocity=[0.0] * 12,
        effort=[1.0] * 12,
    )


def _stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _zenoh_session(endpoints: str):
    """A peer-to-peer Zenoh session on loopback: ``endpoints`` is ``listen`` or ``connect``."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5(f"{endpoints}/endpoints", f'["{ZENOH_ENDPOINT}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def _subscriber(transport: str, ready, results, quiet_s: float) -> None:
    from ddouble.report import ros2

    if transport == "dds":  # the bridge bench's own receiver
        got = [(ns * 1e-9, t) for ns, t in receive_joint_states(DOMAIN, ready, quiet_s)]
        results.put(got)
        return
    t = ros2._types()
    got: list[tuple[float, float]] = []
    session = _zenoh_session("listen")

    def on_sample(sample) -> None:
        now = time.monotonic()
        msg = t.JointState.deserialize(bytes(sample.payload.to_bytes()))
        got.append((_stamp_s(msg), now))

    sub = session.declare_subscriber(ZENOH_KEY, on_sample)
    ready.set()
    last_n, last = -1, time.monotonic()
    while True:
        time.sleep(0.05)
        if len(got) != last_n:
            last_n, last = len(got), time.monotonic()
        elif (got and time.monotonic() - last > quiet_s) or time.monotonic() - last > 30:
            break
    sub.undeclare()
    session.close()
    results.put(got)


def measure(transport: str, seconds: float, warmup_s: float = 2.0) -> dict:
    """One transport: publish for ``warmup_s + seconds`` at 500 Hz, score the last part."""
    ctx = mp.get_context("spawn")
    ready, results = ctx.Event(), ctx.Queue()
    child = ctx.Process(target=_subscriber, args=(transport, ready, results, 2.0), daemon=True)
    child.start()
    ready.wait(30)
    if transport == "dds":
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        from ddouble.report import ros2

        p = ros2.participant(DOMAIN)
        topic = Topic(p, ros2.dds_topic("/real/joint_states"), ros2._types().JointState)
        writer = DataWriter(p, topic, qos=ros2.ros_qos())

        def send(t_s: float) -> None:
            writer.write(_message(t_s))
    else:
        session = _zenoh_session("connect")
        pub = session.declare_publisher(ZENOH_KEY)

        def send(t_s: float) -> None:
            pub.put(_message(t_s).serialize(use_version_2=False))

    time.sleep(1.0)  # discovery
    n_warm, n = int(warmup_s * RATE_HZ), int(seconds * RATE_HZ)
    # (the stamp is the send time: each call stamps its message with its own start)
    paced(n_warm, RATE_HZ, lambda k: send(time.monotonic()))
    sent, cost, _late = paced(n, RATE_HZ, lambda k: send(time.monotonic()))
    got = results.get(timeout=60)
    child.join(10)
    if transport == "zenoh":
        pub.undeclare()
        session.close()
    first = sent[0] - 1e-9
    lat = np.array([arrive - stamp for stamp, arrive in got if stamp >= first]) * 1e3
    return {
        "sent": n,
        "received": int(lat.size),
        "lost": n - int(lat.size),
        "latency_median_ms": float(np.median(lat)) if lat.size else None,
        "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else None,
        "publish_median_ms": float(np.median(cost) * 1e3),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--repeats", type=int, default=2, help="alternating runs per transport")
    args = ap.parse_args()
    try:
        import zenoh  # noqa: F401
    except ImportError:
        print("tools/ros2_transport_compare.py: error: needs `pip install eclipse-zenoh`")
        return 2
    runs: dict[str, list[dict]] = {"dds": [], "zenoh": []}
    for r in range(args.repeats):
        for transport in ("dds", "zenoh") if r % 2 == 0 else ("zenoh", "dds"):
            runs[transport].append(measure(transport, args.seconds))
            print(transport, runs[transport][-1], flush=True)
    summary: dict = {"rate_hz": RATE_HZ, "seconds": args.seconds, "runs": runs}
    for transport, rs in runs.items():
        for key in ("latency_median_ms", "latency_p99_ms", "publish_median_ms"):
            vals = [x[key] for x in rs if x[key] is not None]
            summary[f"{transport}_{key}"] = float(np.median(vals)) if vals else None
        summary[f"{transport}_lost"] = int(sum(x["lost"] for x in rs))
    import os

    summary["load_average_1min"] = os.getloadavg()[0]
    write_summary(Path(args.out), summary)
    print({k: v for k, v in summary.items() if k != "runs"})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
