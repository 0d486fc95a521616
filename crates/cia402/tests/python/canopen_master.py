"""The reference CANopen stack (python canopen 2.4.1) as the master of one nerve simulated
drive on a udp_multicast bus, for nerve-cia402's interop test.

usage: canopen_master.py GROUP PORT NODE

Prints one line per result: "ready", "booted", "device_type XXXXXXXX", "rated_torque N",
"mode_display N", "abort IIII:SS CCCCCCCC" for each request the drive must refuse, and
"heartbeat STATE" once the drive's heartbeat (0x1017 set by SDO) is heard.
"""

import sys
import threading

import canopen


def main():
    group, port, node_id = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    network = canopen.Network()
    network.connect(interface="udp_multicast", channel=group, port=port)
    try:
        node = canopen.RemoteNode(node_id, canopen.ObjectDictionary())
        network.add_node(node)

        # Listen for the boot-up before asking for it, so it cannot slip past.
        booted = threading.Event()
        network.subscribe(0x700 + node_id, lambda cob, data, ts: data == b"\x00" and booted.set())
        print("ready", flush=True)
        node.nmt.send_command(0x82)  # reset communication
        if not booted.wait(10):
            sys.exit("no boot-up")
        print("booted", flush=True)

        def u32(raw):
            return int.from_bytes(raw, "little")

        print(f"device_type {u32(node.sdo.upload(0x1000, 0)):08x}", flush=True)
        print(f"rated_torque {u32(node.sdo.upload(0x6076, 0))}", flush=True)
        # Longer than 4 bytes: python canopen's client reads it by a segmented upload.
        print(f"device_name {node.sdo.upload(0x1008, 0).decode()}", flush=True)
        node.sdo.download(0x6060, 0, bytes([10]))
        print(f"mode_display {node.sdo.upload(0x6061, 0)[0]}", flush=True)

        refused = [
            (0x2000, 0, None),            # no such object
            (0x1000, 1, None),            # no such sub-index
            (0x6041, 0, b"\x00\x00"),     # statusword is read-only
            (0x6060, 0, bytes([3])),      # profile velocity mode: out of range
        ]
        for index, sub, data in refused:
            try:
                if data is None:
                    node.sdo.upload(index, sub)
                else:
                    node.sdo.download(index, sub, data)
                print(f"accepted {index:04x}:{sub:02x}", flush=True)
            except canopen.SdoAbortedError as error:
                print(f"abort {index:04x}:{sub:02x} {error.code:08x}", flush=True)

        node.sdo.download(0x1017, 0, (20).to_bytes(2, "little"))
        state = node.nmt.wait_for_heartbeat(5)
        print(f"heartbeat {state}", flush=True)
    finally:
        network.disconnect()


if __name__ == "__main__":
    main()
