"""CiA 402 drives nerve did not write: python canopen 2.4.1's LocalNode (its SDO server, NMT
slave and heartbeat producer, its object dictionary read from an EDS) as one node per joint
of the paper's two-link arm, on python-can's udp_multicast bus. The CiA 402 state machine,
the SYNC-driven PDOs (packed by the mappings the master wrote, or the EDS's static ones),
the heartbeat consumer with its 0x6007 reaction, and the arm itself (MODEL.md's point-mass
arm, RK4) are this script's own, written from CiA 301 / CiA 402, not from nerve's code.

usage: canopen_drive.py --port PORT --eds FILE --nodes 5,6 --gear 60,80
                        --increments 1048576,10000 --direction 1,-1 --q0 0,1.5708
                        --rate 500 [--group GROUP] [--serials 11,12]
                        [--busy NODE:N] [--warning NODE:CODE:SECONDS]
                        [--velocity-unit NODE:CODE]

--serials sets each drive's 0x1018:04; --busy makes NODE answer its first N SDO uploads
with abort 0x08000022 (canopen's SDO server sends the abort a read callback raises);
--warning makes NODE send EMCY CODE (a warning: its statusword shows no fault) SECONDS
after the first SYNC, and the error reset EMCY (0x0000) 0.5 s later. Where the EDS has
the factor group (acme-ax40-units.eds), each drive's 0x608F:01 is its --increments, and
--velocity-unit sets NODE's SI unit velocity (0x60A9) to CODE (0x00B44700: rev/min), the
unit a drive shipped that way reports (the script's velocities stay increments/s: a start
must refuse it, never run it).

The rated torque (0x6076) and the max torque (0x6072, which clips every target) are the
EDS's.

Prints "ready" once on the bus; at SIGTERM or SIGINT a JSON line with what each drive saw
(SYNCs, TPDOs sent, the state it ended in, the SYNC-to-TPDO time it took).
"""

import argparse
import json
import math
import signal
import struct
import sys
import time

import can
import canopen

M1, M2, L1, L2, G = 2.0, 1.0, 1.0, 1.0, 10.0
BRAKE = 20.0  # rad/s^2: the holding brake's deceleration outside operation enabled
MASTER_TIMEOUT_EMCY = 0x8130

# CiA 402 states and their statusword bits (0x6041, low byte; bit 9 remote).
SWITCH_ON_DISABLED, READY, SWITCHED_ON, ENABLED, QUICK_STOP, FAULT = range(6)
STATUS = {
    SWITCH_ON_DISABLED: 0x0040,
    READY: 0x0021,
    SWITCHED_ON: 0x0023,
    ENABLED: 0x0027,
    QUICK_STOP: 0x0007,
    FAULT: 0x0008,
}


def dynamics(q, dq, tau):
    """ddq of the paper's arm (MODEL.md): M ddq + C dq + G = tau."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    m11 = (M1 + M2) * L1 * L1 + M2 * L2 * L2 + 2 * M2 * L1 * L2 * c2
    m12 = M2 * L2 * L2 + M2 * L1 * L2 * c2
    m22 = M2 * L2 * L2
    h = M2 * L1 * L2 * s2
    cdq = (-h * dq[1] * dq[0] - h * (dq[0] + dq[1]) * dq[1], h * dq[0] * dq[0])
    g = ((M1 + M2) * G * L1 * c1 + M2 * G * L2 * c12, M2 * G * L2 * c12)
    b = (tau[0] - cdq[0] - g[0], tau[1] - cdq[1] - g[1])
    det = m11 * m22 - m12 * m12
    return ((m22 * b[0] - m12 * b[1]) / det, (m11 * b[1] - m12 * b[0]) / det)


def rk4(q, dq, tau, dt):
    def f(x):
        a = dynamics(x[:2], x[2:], tau)
        return (x[2], x[3], a[0], a[1])

    x = (q[0], q[1], dq[0], dq[1])
    k1 = f(x)
    k2 = f(tuple(x[i] + dt / 2 * k1[i] for i in range(4)))
    k3 = f(tuple(x[i] + dt / 2 * k2[i] for i in range(4)))
    k4 = f(tuple(x[i] + dt * k3[i] for i in range(4)))
    y = tuple(x[i] + dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4))
    return [y[0], y[1]], [y[2], y[3]]


class Drive:
    """One joint's drive: a LocalNode and the CiA 402 side around it."""

    def __init__(self, network, node_id, eds, gear, increments, direction):
        self.node = canopen.LocalNode(node_id, eds)
        self.id = node_id
        network.add_node(self.node)
        self.gear, self.increments = gear, increments
        self.direction = direction
        if 0x608F in self.node.object_dictionary:
            self.node.sdo[0x608F][1].raw = increments
        self.rated_nm = self.node.sdo[0x6076].raw / 1000.0
        self.max_permille = self.node.sdo[0x6072].raw
        self.state = SWITCH_ON_DISABLED
        self.controlword = 0
        self.target_permille = 0
        self.applied_nm = 0.0
        self.syncs = 0
        self.tpdos = 0
        self.master_seen = None
        self.emcy_sent = []
        self.busy_left = 0
        # Serving one of the master's SDO requests (the script's own reads and canopen's
        # go through the same callbacks, and are never answered busy).
        self.serving = False
        self.node.add_read_callback(self.on_read)
        self.node.add_write_callback(self.on_write)
        self.mode = 0
        # The PDO and heartbeat set-up, read from the dictionary again after each SDO write
        # there (reading it per SYNC would take most of a period in Python).
        self.pdo_setup = None
        self.consumer = (0, 0)
        self.changed = True

    # What the master reads by SDO: the live values.
    def on_read(self, index, subindex, od):
        if self.busy_left > 0 and self.serving:
            self.busy_left -= 1
            raise canopen.SdoAbortedError(0x08000022)
        if index == 0x6041:
            return self.statusword()
        if index == 0x6061:
            return self.mode
        if index == 0x6060:
            return self.mode
        return None

    def on_write(self, index, subindex, od, data):
        self.changed = True
        if 0x1400 <= index < 0x1C00:
            self.pdo_setup = None
        if index == 0x1016 and subindex == 1:
            entry = struct.unpack("<I", data)[0]
            self.consumer = ((entry >> 16) & 0x7F, entry & 0xFFFF)
        if index == 0x6060:
            self.mode = struct.unpack("<b", data)[0]
        if index == 0x6040:
            self.command(struct.unpack("<H", data)[0])

    def statusword(self):
        word = STATUS[self.state] | 0x0200  # remote
        if self.state in (READY, SWITCHED_ON, ENABLED, QUICK_STOP):
            word |= 0x0010  # voltage enabled
        if self.state == QUICK_STOP:
            word &= ~0x0020
        return word

    def command(self, cw):
        """The CiA 402 transitions a controlword asks for."""
        self.changed = True
        old, self.controlword = self.controlword, cw
        s = self.state
        if s == FAULT:
            if cw & 0x80 and not old & 0x80:
                self.state = SWITCH_ON_DISABLED
            return
        if cw & 0x02 == 0:  # disable voltage
            self.state = SWITCH_ON_DISABLED
        elif cw & 0x06 == 0x02:  # quick stop
            self.state = QUICK_STOP if s in (ENABLED, QUICK_STOP) else SWITCH_ON_DISABLED
        elif s == QUICK_STOP:
            pass  # quick stop option 5-8: stays until disable voltage
        elif cw & 0x87 == 0x06:  # shutdown
            self.state = READY
        elif cw & 0x8F == 0x07:  # switch on, or disable operation
            if s in (READY, SWITCHED_ON, ENABLED):
                self.state = SWITCHED_ON
        elif cw & 0x8F == 0x0F:  # enable operation
            if s in (READY, SWITCHED_ON, ENABLED):
                self.state = ENABLED

    def torque_nm(self):
        """The joint torque the drive applies (CST, operation enabled) or None (brake)."""
        if self.state != ENABLED or self.mode != 10:
            return None
        permille = max(-self.max_permille, min(self.max_permille, self.target_permille))
        return permille / 1000.0 * self.rated_nm * self.gear * self.direction

    def raw(self, index, sub):
        return self.node.sdo[index][sub].raw

    def setup(self):
        """The valid synchronous TPDOs (COB-ID, [object]) and RPDOs {COB-ID: [(object, bits)]}."""
        if self.pdo_setup is None:
            tpdos, rpdos = [], {}
            od = self.node.object_dictionary
            for n in range(4):
                if 0x1800 + n in od:
                    cob_id = self.raw(0x1800 + n, 1)
                    if not cob_id & 0x80000000 and self.raw(0x1800 + n, 2) == 1:
                        entries = [self.raw(0x1A00 + n, s) for s in range(1, self.raw(0x1A00 + n, 0) + 1)]
                        tpdos.append((cob_id & 0x7FF, [(e >> 16, (e >> 8) & 0xFF) for e in entries]))
                if 0x1400 + n in od:
                    cob_id = self.raw(0x1400 + n, 1)
                    if not cob_id & 0x80000000:
                        entries = [self.raw(0x1600 + n, s) for s in range(1, self.raw(0x1600 + n, 0) + 1)]
                        rpdos[cob_id & 0x7FF] = [(e >> 16, e & 0xFF) for e in entries]
            self.pdo_setup = (tpdos, rpdos)
        return self.pdo_setup

    def heartbeat_watch(self, now):
        """0x1016:01 (master node << 16 | ms) and 0x6007's reaction to a silent master."""
        timeout_ms = self.consumer[1]
        if timeout_ms == 0 or self.master_seen is None:
            return
        if now - self.master_seen > timeout_ms / 1000.0 and self.state == ENABLED:
            self.state = QUICK_STOP
            self.node.emcy.send(MASTER_TIMEOUT_EMCY, 0x10)
            self.emcy_sent.append(MASTER_TIMEOUT_EMCY)


def tpdo_frames(drive, q, dq, applied_nm):
    """The drive's valid synchronous TPDOs, packed by their mappings."""
    k = drive.gear * drive.increments / (2 * math.pi) * drive.direction
    values = {
        (0x6041, 0): ("<H", drive.statusword()),
        (0x6064, 0): ("<i", round(q * k)),
        (0x606C, 0): ("<i", round(dq * k)),
        (0x6077, 0): ("<h", round(drive.direction * applied_nm / drive.gear / drive.rated_nm * 1000)),
    }
    frames = []
    for cob_id, objects in drive.setup()[0]:
        data = b"".join(struct.pack(*values[o]) for o in objects)
        frames.append((cob_id, data))
    return frames


def on_rpdo(drive, cob_id, data):
    """An RPDO packed by its mapping: the controlword and the target torque."""
    objects = drive.setup()[1].get(cob_id)
    if objects is None:
        return False
    at = 0
    for index, bits in objects:
        chunk = data[at : at + bits // 8]
        at += bits // 8
        if index == 0x6040:
            drive.command(struct.unpack("<H", chunk)[0])
        elif index == 0x6071:
            drive.target_permille = struct.unpack("<h", chunk)[0]
            drive.changed = True
    return True


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--group", default="ff15:7079:7468:6f6e:6465:6d6f:6d63:6173")  # python-can's IPv6 default
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--eds", required=True)
    p.add_argument("--nodes", required=True)
    p.add_argument("--gear", required=True)
    p.add_argument("--increments", required=True)
    p.add_argument("--direction", required=True)
    p.add_argument("--q0", required=True)
    p.add_argument("--rate", type=float, required=True)
    p.add_argument("--substeps", type=int, default=4)
    p.add_argument("--serials")
    p.add_argument("--busy")
    p.add_argument("--warning")
    p.add_argument("--velocity-unit")
    a = p.parse_args()
    floats = lambda s: [float(v) for v in s.split(",")]
    ints = lambda s: [int(v) for v in s.split(",")]

    bus = can.Bus(interface="udp_multicast", channel=a.group, port=a.port)
    network = canopen.Network(bus)
    drives = [
        Drive(network, n, a.eds, g, i, d)
        for n, g, i, d in zip(ints(a.nodes), floats(a.gear), ints(a.increments), ints(a.direction))
    ]
    if a.serials:
        for d, serial in zip(drives, ints(a.serials)):
            d.node.sdo[0x1018][4].raw = serial
    by_node = {d.id: d for d in drives}
    if a.busy:
        node, n = ints(a.busy.replace(":", ","))
        by_node[node].busy_left = n
    if a.velocity_unit:
        node, code = a.velocity_unit.split(":")
        by_node[int(node)].node.sdo[0x60A9].raw = int(code, 0)
    warning = None  # (drive, code, seconds after the first SYNC, sent, cleared)
    if a.warning:
        node, code, at = a.warning.split(":")
        warning = [by_node[int(node)], int(code, 0), float(at), False, False]
    first_sync = None
    by_rpdo = {}
    for d in drives:
        for n in range(4):
            by_rpdo[0x200 + 0x100 * n + d.id] = d
    q, dq = floats(a.q0), [0.0, 0.0]
    period = 1.0 / a.rate
    latencies = []
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    print("ready", flush=True)

    def step(q, dq):
        """One period ahead: the arm under the drives' torques, or held by each joint's
        brake; the torques applied; and the TPDOs that will report it, ready to send."""
        torques = [d.torque_nm() for d in drives]
        if all(t is not None for t in torques):
            h = period / a.substeps
            for _ in range(a.substeps):
                q, dq = rk4(q, dq, torques, h)
        else:
            # A joint whose drive does not enable holds by its brake; the arm is held still.
            dq = [math.copysign(max(abs(v) - BRAKE * period, 0.0), v) for v in dq]
            q = [x + v * period for x, v in zip(q, dq)]
            torques = [0.0 for _ in drives]
        messages = []
        for j, d in enumerate(drives):
            if d.node.nmt.state == "OPERATIONAL":
                for cob_id, payload in tpdo_frames(d, q[j], dq[j], torques[j]):
                    messages.append((d, can.Message(arbitration_id=cob_id, data=payload,
                                                    is_extended_id=False)))
        return q, dq, torques, messages

    # The next period is computed while the bus is quiet, after anything that changes it,
    # and the loop polls from shortly before the next SYNC is due: a SYNC is answered at once.
    ahead = None
    computed_at_sync = 0
    spin_from = 0.0
    while not stop:
        changed = any(d.changed for d in drives)
        now = time.monotonic()
        wait = 0.0 if changed or ahead is None or now >= spin_from else min(0.05, spin_from - now)
        msg = bus.recv(wait)
        now = time.monotonic()
        if msg is None:
            if changed or ahead is None:
                for d in drives:
                    d.heartbeat_watch(now)
                    d.changed = False
                ahead = step(q, dq)
            continue
        if msg.is_error_frame or msg.is_extended_id:
            continue
        cob, data = msg.arbitration_id, bytes(msg.data)
        if cob == 0x80:  # SYNC: the arm moves one period, then each drive reports
            first_sync = first_sync or now
            if warning and not warning[4]:
                w, code, at = warning[:3]
                if not warning[3] and now - first_sync >= at:
                    w.node.emcy.send(code, 0x01)
                    w.emcy_sent.append(code)
                    warning[3] = True
                elif warning[3] and now - first_sync >= at + 0.5:
                    w.node.emcy.reset()
                    warning[4] = True
            if ahead is None or any(d.changed for d in drives):
                ahead = step(q, dq)
                computed_at_sync += 1
            q, dq, applied, messages = ahead
            ahead = None
            for d, m in messages:
                bus.send(m)
                d.tpdos += 1
            latencies.append(time.monotonic() - now)
            for j, d in enumerate(drives):
                d.applied_nm = applied[j]
                d.syncs += 1
                d.changed = True  # the next period starts from here
            spin_from = now + period - 0.0003
            continue
        if cob in by_rpdo and on_rpdo(by_rpdo[cob], cob, data):
            continue
        if cob == 0x000 and len(data) == 2:
            # NMT: canopen's slave keeps the state; a reset answers with a boot-up and
            # enters pre-operational (which starts its heartbeat from 0x1017).
            command, target = data
            for d in drives:
                if target in (0, d.id):
                    d.changed = True
                    if command in (0x81, 0x82):
                        d.node.nmt.state = "RESET COMMUNICATION"
                        d.node.nmt.state = "PRE-OPERATIONAL"
                        d.state = SWITCH_ON_DISABLED
                    else:
                        d.node.nmt.on_command(cob, data, now)
            continue
        if 0x700 <= cob <= 0x77F and len(data) == 1:
            for d in drives:
                if d.consumer[1] and cob - 0x700 == d.consumer[0]:
                    d.master_seen = now
            continue
        serving = by_node.get(cob - 0x600)
        if serving:
            serving.serving = True
        network.notify(cob, data, now)
        if serving:
            serving.serving = False

    latencies.sort()
    pick = lambda f: round(latencies[int(f * (len(latencies) - 1))] * 1e6, 1) if latencies else None
    print(json.dumps({
        "drives": [{
            "node": d.id, "syncs": d.syncs, "tpdos": d.tpdos, "state": d.state,
            "statusword": d.statusword(), "emcy": d.emcy_sent, "busy_left": d.busy_left,
        } for d in drives],
        "sync_to_tpdo_us": {"p50": pick(0.5), "p99": pick(0.99), "max": pick(1.0)},
        "q": q, "dq": dq, "computed_at_sync": computed_at_sync,
    }), flush=True)
    for d in drives:
        d.node.nmt.stop_heartbeat()
    bus.shutdown()


if __name__ == "__main__":
    main()
