"""A peer nerve did not write trying to attach to a running cell's loop services.

    python3 tools/peers/attach_loop_services.py NAMESPACE TOPIC:TYPE_NAME:SIZE ...

For each service (e.g. ``state:nerve::StateSample:376``) it opens ``nerve/NAMESPACE/TOPIC``
with PyPI's iceoryx2 (0.9.3, as nerve pins) and a ctypes payload of the right type name,
size and alignment, then tries to add a subscriber and a publisher to it. A loop thread
whose publisher gained a subscriber would allocate inside its next sends; nerve sizes each
loop service for its own ports exactly, so both must be refused. Prints one JSON object:
{topic: {"open": ..., "subscriber": ..., "publisher": ...}}, each "ok" or "refused: <error>".
"""
import ctypes
import json
import sys

import iceoryx2 as iox


def payload(type_name, size):
    class Payload(ctypes.Structure):
        _fields_ = [("words", ctypes.c_uint64 * (size // 8))]

        @staticmethod
        def type_name():
            return type_name

    return Payload


def attempt(make):
    try:
        port = make()
    except Exception as e:  # the iceoryx2 bindings raise one class per operation
        return f"refused: {type(e).__name__}: {e}", None
    return "ok", port


def main():
    iox.set_log_level_from_env_or(iox.LogLevel.Error)
    namespace, services = sys.argv[1], sys.argv[2:]
    node = (
        iox.NodeBuilder.new()
        .signal_handling_mode(iox.SignalHandlingMode.Disabled)
        .create(iox.ServiceType.Ipc)
    )
    out = {}
    for spec in services:
        topic, rest = spec.split(":", 1)
        type_name, size = rest.rsplit(":", 1)
        result = {}
        opened, service = attempt(
            lambda: node.service_builder(iox.ServiceName.new(f"nerve/{namespace}/{topic}"))
            .publish_subscribe(payload(type_name, int(size)))
            .open()
        )
        result["open"] = opened
        if service is not None:
            result["subscriber"], sub = attempt(lambda: service.subscriber_builder().create())
            result["publisher"], pub = attempt(lambda: service.publisher_builder().create())
            # Let go at once, whatever was granted: nothing stays attached.
            del sub, pub
            del service
        out[topic] = result
    del node
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
