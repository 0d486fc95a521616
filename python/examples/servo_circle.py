"""Streams a circle to a running nerve cell with servo targets, at 250 Hz by default.

    python3 python/examples/servo_circle.py paper-two-link [--rate 250] [--seconds 4]
        [--radius 0.05] [--socket /run/nerve/paper-two-link.sock]

Claims control, starts the circle where the arm's tip stands (its centre one radius to the
side), sends one target a period with its velocity, then holds and releases control. Needs a
task-space cell (the paper cell's). Prints what the cell reported: how far the arm was from
each target, and the targets it refused as stale.
"""
import argparse
import math
import sys
import time

from nerve_client import Client


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("namespace")
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--radius", type=float, default=0.05)
    ap.add_argument("--frequency", type=float, default=0.5, help="turns per second")
    ap.add_argument("--socket")
    a = ap.parse_args()
    cell = (Client.connect_socket(a.socket, name="servo_circle") if a.socket
            else Client.connect(a.namespace, name="servo_circle"))
    with cell:
        cell.claim()
        start = cell.state().position
        centre = (start[0] - a.radius, start[1])
        w = 2 * math.pi * a.frequency
        period = 1.0 / a.rate
        t0 = time.monotonic()
        sent, worst = 0, 0.0
        while True:
            t = time.monotonic() - t0
            if t > a.seconds:
                break
            target = [centre[0] + a.radius * math.cos(w * t), centre[1] + a.radius * math.sin(w * t)]
            velocity = [-a.radius * w * math.sin(w * t), a.radius * w * math.cos(w * t)]
            cell.servo(task=target, velocity=velocity)
            sent += 1
            s = cell.status()
            if s is not None:
                worst = max(worst, math.dist(s.position, target))
            # The next period's start, not a fixed sleep: the stream keeps its rate.
            time.sleep(max(0.0, t0 + sent * period - time.monotonic()))
        refused = cell.refusals()
        cell.hold().wait(timeout=5.0)
        s = cell.state()
        cell.release()
    print(f"servo_circle: {sent} targets at {sent / a.seconds:.0f} Hz, the tip at most "
          f"{worst * 1000:.1f} mm from the newest target, {s.raw.stale} stale, "
          f"{len(refused)} refused; holding at {[round(x, 4) for x in s.position]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
