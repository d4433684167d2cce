"""Benchmark of the bridge's DDS transport: the cost of writing and taking one message, and a
stream between two participants on this machine.

    python benchmarks/bridge.py [--repeats 2000] [--rate 200] [--seconds 2] [--domain-id 42]

Prints the median wall time of writing one ``WrenchStamped``, ``JointState`` (6 joints) and
``PoseStamped`` with the bridge's Node (Cyclone DDS's Python binding, the bridge's QoS and
configuration), of taking one sample and of an empty take, and how many of a ``--rate`` Hz
stream of ``WrenchStamped`` written for ``--seconds`` a second participant received (needs the
ros2 extra). Figures, not checks: the machine's load moves them.
"""

from __future__ import annotations

import argparse
import statistics
import time


def main(argv=None) -> int:
    from drake_suture.bridge import messages as msg
    from drake_suture.bridge.transport import Node

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=2000)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--domain-id", type=int, default=42)
    args = parser.parse_args(argv)
    a, b = Node(args.domain_id), Node(args.domain_id)
    samples = {"/bench/wrench": msg.WrenchStamped(header=msg.header(1.0)),
               "/bench/js": msg.JointState(header=msg.header(1.0), name=["j"] * 6, position=[0.1] * 6,
                                           velocity=[0.0] * 6, effort=[0.0] * 6),
               "/bench/cp": msg.PoseStamped(header=msg.header(1.0))}
    for name, sample in samples.items():
        b.reader(name, type(sample))
        a.writer(name, type(sample))
    time.sleep(1.0)  # discovery
    for name, sample in samples.items():
        costs = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            a.write(name, sample)
            costs.append(time.perf_counter() - t)
        b.take(name)
        print(f"write {type(sample).__name__:14s} median {statistics.median(costs) * 1e6:7.1f} us")
    takes, empty = [], []
    for _ in range(min(args.repeats, 500)):
        a.write("/bench/cp", samples["/bench/cp"])
        time.sleep(0.0005)
        t = time.perf_counter()
        b.take("/bench/cp")
        takes.append(time.perf_counter() - t)
        t = time.perf_counter()
        b.take("/bench/cp")
        empty.append(time.perf_counter() - t)
    print(f"take one PoseStamped median {statistics.median(takes) * 1e6:7.1f} us; an empty take "
          f"{statistics.median(empty) * 1e6:5.1f} us")
    n = int(args.rate * args.seconds)
    received = 0
    start = time.perf_counter()
    for k in range(n):
        a.write("/bench/wrench", msg.WrenchStamped(header=msg.header(k / args.rate)))
        received += len(b.take("/bench/wrench"))
        time.sleep(max(0.0, start + (k + 1) / args.rate - time.perf_counter()))
    time.sleep(0.1)
    received += len(b.take("/bench/wrench"))
    wall = time.perf_counter() - start
    print(f"stream: {received}/{n} WrenchStamped received, written at {n / wall:.1f} Hz of wall time")
    a.close()
    b.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
