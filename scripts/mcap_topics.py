#!/usr/bin/env python3
"""Reads a millpose recording (REC.mcap) with the PyPI `mcap` reader, the way outside tools do: every
message decoded as JSON, its log time checked against its host time. Prints one JSON line: the messages per
topic and each schema's encoding.

    pip install mcap==1.6.0 && python3 scripts/mcap_topics.py m1.mcap
"""

import json
import sys

from mcap.reader import make_reader


def main(path):
    counts = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        schemas = {s.name: s.encoding for s in reader.get_summary().schemas.values()}
        for _schema, channel, message in reader.iter_messages():
            decoded = json.loads(message.data)
            if channel.message_encoding != "json":
                raise SystemExit(f"{channel.topic}: encoding {channel.message_encoding}")
            if message.log_time != max(0, decoded.get("host_ts_ns", 0)):
                raise SystemExit(f"{channel.topic}: log time {message.log_time} is not the host time")
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    print(json.dumps({"counts": counts, "schemas": schemas}))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    main(sys.argv[1])
