"""Reads an EDS or DCF with python canopen's EDS reader and prints what it holds as JSON:
the node id, the device information, and every object's value entries (index >= 0x1000;
the DummyUsage data types are left out) with their name, data type, access type, PDO
mapping, default and (a DCF's) parameter value, `$NODEID` resolved with the given node."""

import json
import sys

import canopen
from canopen import objectdictionary as od_mod

path, node = sys.argv[1], sys.argv[2]
od = canopen.import_od(path, None if node == "-" else int(node))
info = od.device_information


def entry(var):
    return {
        "name": var.name,
        "data_type": var.data_type,
        "access": var.access_type,
        "pdo_mappable": bool(var.pdo_mappable),
        "default": getattr(var, "default", None),
        "value": getattr(var, "value", None),
    }


objects = {}
for index, obj in od.items():
    if not isinstance(index, int) or index < 0x1000:
        continue
    if isinstance(obj, od_mod.ODVariable):
        objects[f"{index:04x}:00"] = entry(obj)
    else:
        for sub, var in obj.items():
            if isinstance(sub, int):
                objects[f"{index:04x}:{sub:02x}"] = entry(var)

print(json.dumps({
    "node_id": od.node_id,
    "vendor_number": info.vendor_number,
    "product_number": info.product_number,
    "revision_number": info.revision_number,
    "nr_of_rx_pdo": info.nr_of_RXPDO,
    "nr_of_tx_pdo": info.nr_of_TXPDO,
    "baud_rates_kbit": sorted(r // 1000 for r in info.allowed_baudrates),
    "objects": objects,
}, sort_keys=True))
