"""nerve bench's Python side of the command path: python/nerve_client servoing a running
cell, as a user's script does.

    python3 -c "$(this file)" NAMESPACE SPACE SECONDS RATE_HZ

Waits up to 30 s for the cell to be up and at rest, claims control, sends a servo target (the
pose the arm holds, in the cell's SPACE, "joint" or "task") every 1 / RATE_HZ s for SECONDS,
and between sends reads the status: each command the loop took carries when this script sent
it, when the broker read it and when the loop took it (CLOCK_MONOTONIC, the clock of every
process on the host). Releases control and prints one JSON object: {"sent": n, "taken":
[[sent_ns, brokered_ns, taken_ns], ...]}. Errors go to stderr with exit status 1.
"""
import json
import sys
import time

from nerve_client import Client, Error


def connect(namespace, patience_s):
    until = time.monotonic() + patience_s
    while True:
        try:
            return Client.connect(namespace, name="bench-python")
        except Error:
            if time.monotonic() > until:
                raise
            time.sleep(0.1)


def main():
    namespace, space, seconds, rate = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
    cell = connect(namespace, 30.0)
    with cell:
        until = time.monotonic() + 30.0
        while True:
            s = cell.state(timeout=30.0)
            if s.phase == "held":
                break
            if time.monotonic() > until:
                raise Error(f"the cell did not come to rest: {s}")
            time.sleep(0.005)
        cell.claim(timeout=5.0)
        pose = cell.state().position
        target = {"joints": pose} if space == "joint" else {"task": pose}
        period = 1.0 / rate
        start_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        t0 = time.monotonic()
        sent, taken, last = 0, [], 0
        while time.monotonic() - t0 < seconds:
            if time.monotonic() >= t0 + sent * period:
                cell.servo(**target)
                sent += 1
            s = cell.status()
            if s is not None:
                r = s.raw
                if r.last_sent_ns != last and r.last_sent_ns >= start_ns:
                    last = r.last_sent_ns
                    taken.append([r.last_sent_ns, r.last_brokered_ns, r.last_taken_ns])
            time.sleep(0.00025)
        cell.release()
    print(json.dumps({"sent": sent, "taken": taken}))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Error as e:
        print(f"bench-python: {e}", file=sys.stderr)
        sys.exit(1)
