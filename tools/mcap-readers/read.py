"""Reads MCAP files with the `mcap` package's make_reader on a file, which is its
SeekingReader: the summary's chunk indexes, each chunk's channels from its message index
offsets, then the messages in log-time order.

    python3 tools/mcap-readers/read.py FILE.mcap...

Prints one JSON object: for each file either {"reader", "chunks", "messages": {topic: count}}
or {"reader", "error": "..."}. Exits 0 when every file was read, 1 otherwise.
"""

import json
import sys

from mcap.reader import SeekingReader, make_reader


def count(path):
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        name = type(reader).__name__
        if not isinstance(reader, SeekingReader):
            return {"reader": name, "error": "make_reader did not return a SeekingReader"}
        summary = reader.get_summary()
        if summary is None:
            return {"reader": name, "error": "no summary section"}
        # Every channel the summary names, so a channel the reader yields nothing of shows as 0.
        messages = {channel.topic: 0 for channel in summary.channels.values()}
        for _schema, channel, _message in reader.iter_messages():
            messages[channel.topic] += 1
        return {"reader": name, "chunks": len(summary.chunk_indexes), "messages": messages}


def main(paths):
    if not paths:
        print("usage: python3 read.py FILE.mcap...", file=sys.stderr)
        return 2
    results = {}
    failed = False
    for path in paths:
        try:
            results[path] = count(path)
        except Exception as error:  # noqa: BLE001 - reported per file, as the Node reader does
            failed = True
            results[path] = {"reader": "SeekingReader", "error": f"{type(error).__name__}: {error}"}
    print(json.dumps(results))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
