"""Reads a candump log with python-can's can.CanutilsLogReader and prints one line per
message: "TIMESTAMP CHANNEL ID EXT REMOTE ERROR DLC DATA" (as peer.py describes frames).

usage: read_log.py PATH
"""

import sys

import can

for msg in can.CanutilsLogReader(sys.argv[1]):
    data = bytes(msg.data or b"").hex().upper() or "-"
    print(f"{msg.timestamp:.6f} {msg.channel} {msg.arbitration_id:X} {int(msg.is_extended_id)} "
          f"{int(msg.is_remote_frame)} {int(msg.is_error_frame)} {msg.dlc} {data}")
