"""Streams a circle to a running nerve cell with servo targets, at 250 Hz by default.

    python3 python/examples/servo_circle.py paper-two-link [--rate 250] [--seconds 4]
        [--radius 0.05] [--ramp 0.5] [--socket /run/nerve/paper-two-link.sock]

Claims control, starts the circle where the arm's tip stands (its centre one radius to the
side), comes up to speed smoothly, sends one target a period with the circle's velocity and
acceleration there, then holds and releases control. Needs a task-space cell (the paper
cell's). Prints what the cell reported: how far its reference and the arm's tip were from
the path (at the time each status is for: the median, the 99th percentile and the worst), and
the targets it refused as stale. The worst is this machine's as much as the cell's: a target
that reaches the cell late (this process, or the host, held up) is followed from where the
cell took it, so the reference lags the path by the delay.
"""
import argparse
import math
import sys
import time

from nerve_client import Client


def circle(centre, r, w, ramp, t):
    """The point at t on a circle run up to w rad/s over `ramp` s, its velocity and its
    acceleration: the angle's rate follows a smoothstep, so the stream starts at rest."""
    if t < ramp:
        u = t / ramp
        th = w * ramp * (u ** 3 - u ** 4 / 2)
        dth = w * (3 * u * u - 2 * u ** 3)
        ddth = w * (6 * u - 6 * u * u) / ramp
    else:
        th, dth, ddth = w * (ramp / 2 + t - ramp), w, 0.0
    c, s = math.cos(th), math.sin(th)
    target = [centre[0] + r * c, centre[1] + r * s]
    velocity = [-r * dth * s, r * dth * c]
    acceleration = [-r * ddth * s - r * dth * dth * c, r * ddth * c - r * dth * dth * s]
    return target, velocity, acceleration


def spread(offs, digits):
    """'p50 X mm, p99 Y mm, at most Z mm' of distances in metres."""
    if not offs:
        return "never in servo"
    offs = sorted(offs)
    pick = lambda q: offs[min(len(offs) - 1, int(q * len(offs)))] * 1000
    return (f"p50 {pick(0.5):.{digits}f} mm, p99 {pick(0.99):.{digits}f} mm, "
            f"at most {offs[-1] * 1000:.{digits}f} mm")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("namespace")
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--radius", type=float, default=0.05)
    ap.add_argument("--frequency", type=float, default=0.5, help="turns per second")
    ap.add_argument("--ramp", type=float, default=0.5,
                    help="seconds to come up to speed (smoothly: no step in velocity)")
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
        sent, ref_off, tip_off = 0, [], []
        while True:
            t = time.monotonic() - t0
            if t > a.seconds:
                break
            target, velocity, acceleration = circle(centre, a.radius, w, a.ramp, t)
            cell.servo(task=target, velocity=velocity, acceleration=acceleration)
            sent += 1
            s = cell.status()
            if s is not None and s.phase == "servo":
                # The path at the status's tick (its measurement's time, the time its
                # reference is for), beside the reference and the arm's tip.
                on_path, _, _ = circle(centre, a.radius, w, a.ramp, s.raw.t_ns * 1e-9 - t0)
                ref_off.append(math.dist(s.reference, on_path))
                tip_off.append(math.dist(s.position, on_path))
            # The next period's start, not a fixed sleep: the stream keeps its rate.
            time.sleep(max(0.0, t0 + sent * period - time.monotonic()))
        refused = cell.refusals()
        cell.hold().wait(timeout=5.0)
        s = cell.state()
        cell.release()
    print(f"servo_circle: {sent} targets at {sent / a.seconds:.0f} Hz, the reference "
          f"{spread(ref_off, 3)} and the tip {spread(tip_off, 1)} off the path, "
          f"{s.raw.stale} stale, "
          f"{len(refused)} refused; holding at {[round(x, 4) for x in s.position]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
