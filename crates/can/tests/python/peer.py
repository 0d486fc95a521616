"""A python-can peer on a udp_multicast bus, for nerve-can's interop tests and benchmark.

usage: peer.py GROUP PORT

Prints "ready" once it has joined the bus. Then, for every frame another endpoint sends, it
prints one line "ID EXT REMOTE ERROR DLC DATA" (id in hex, flags 0/1, data in hex or "-")
and sends the same frame back, with python-can's own encoding. Two requests are frames of
their own (29-bit ids):
  0x1FFFFFFE "fd"  -> sends a CAN FD frame, then a classic frame 0x321 "after"
  0x1FFFFFFF "bye" -> exits
python-can reads its own datagrams back; the frames this peer sent are recognised by their
content and not echoed again.
"""

import sys
from collections import Counter

import can

FD_REQUEST = 0x1FFFFFFE
BYE = 0x1FFFFFFF


def key(msg):
    return (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame,
            msg.is_error_frame, msg.dlc, bytes(msg.data), msg.is_fd)


def describe(msg):
    data = bytes(msg.data).hex().upper() or "-"
    return (f"{msg.arbitration_id:X} {int(msg.is_extended_id)} {int(msg.is_remote_frame)} "
            f"{int(msg.is_error_frame)} {msg.dlc} {data}")


def main():
    group, port = sys.argv[1], int(sys.argv[2])
    bus = can.Bus(interface="udp_multicast", channel=group, port=port)
    own = Counter()

    def send(msg):
        own[key(msg)] += 1
        bus.send(msg)

    print("ready", flush=True)
    try:
        while True:
            msg = bus.recv(timeout=30)
            if msg is None:
                sys.exit("no frame for 30 s")
            k = key(msg)
            if own[k] > 0:
                own[k] -= 1
                continue
            if msg.is_extended_id and msg.arbitration_id == BYE:
                return
            if msg.is_extended_id and msg.arbitration_id == FD_REQUEST:
                send(can.Message(arbitration_id=0x123, is_extended_id=False, is_fd=True,
                                 data=bytes(range(12))))
                send(can.Message(arbitration_id=0x321, is_extended_id=False, data=b"after"))
                continue
            print(describe(msg), flush=True)
            send(can.Message(
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                dlc=msg.dlc,
                data=msg.data,
            ))
    finally:
        bus.shutdown()


if __name__ == "__main__":
    main()
