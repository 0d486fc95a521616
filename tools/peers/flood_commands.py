"""A client that floods a running cell with commands, as fast as PyPI's iceoryx2 publishes.

    python3 tools/peers/flood_commands.py NAMESPACE SECONDS [--without-control]

It joins with nerve_client, claims control (unless --without-control) and then, for
SECONDS, publishes servo targets where the arm's reference stands straight onto the cell's
command service (send_copy, no wake-up per command: the most a misbehaving client can push).
Then, still through nerve_client, it holds and releases, which must still work. Prints one
JSON object: {"sent": N, "seconds": S, "held": true|false}.
"""
import ctypes
import json
import os
import sys
import time

from nerve_client import Client, wire


def main():
    namespace, seconds = sys.argv[1], float(sys.argv[2])
    control = "--without-control" not in sys.argv[3:]
    with Client.connect(namespace, name="flood") as cell:
        if control:
            cell.claim()
        here = cell.state().reference
        c = wire.CommandSample()
        c.client, c.kind, c.space, c.pid = cell.id, wire.SERVO, wire.TASK_SPACE, os.getpid()
        c.count, c.points, c.at_seq = len(here), 1, wire.ASAP
        c.velocity_scaling = c.acceleration_scaling = 1.0
        c.derivatives = wire.HAS_VELOCITY | wire.HAS_ACCELERATION
        for i, x in enumerate(here):
            c.values[i] = x
        name = b"flood"
        ctypes.memmove(c.name, name, len(name))
        publisher = cell._link.publisher
        seq, next_id = cell._seq, cell._next_id
        sent, start = 0, time.monotonic()
        while time.monotonic() - start < seconds:
            c.sent_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            for _ in range(1000):
                c.seq, c.id = seq, next_id
                publisher.send_copy(c)
                seq += 1
                next_id += 1
            sent += 1000
        elapsed = time.monotonic() - start
        cell._seq, cell._next_id = seq, next_id
        held = False
        if control:
            cell.hold().wait(timeout=5.0)
            cell.release()
            held = True
    print(json.dumps({"sent": sent, "seconds": elapsed, "held": held}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
