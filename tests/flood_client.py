"""A hostile zenoh client for tests/realtime/test_floods.py: floods keys with large puts as fast as it can.

    python tests/flood_client.py CONFIG_JSON SECONDS SIZE KEY [KEY ...]

CONFIG_JSON: {config path: value} inserted into a default zenoh.Config (the attacker's own choice: shared
memory on, zenoh's 1 GiB message bound). Prints {"sent": n, "bytes": b} on stdout.
"""

import json
import os
import sys
import time

import zenoh


def main() -> None:
    conf_items, seconds, size, keys = json.loads(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
    conf = zenoh.Config()
    for k, v in conf_items.items():
        conf.insert_json5(k, json.dumps(v))
    session = zenoh.open(conf)
    pubs = [session.declare_publisher(k, congestion_control=zenoh.CongestionControl.DROP) for k in keys]
    data = os.urandom(size)
    n = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        pubs[n % len(pubs)].put(data)
        n += 1
    for p in pubs:
        p.undeclare()
    session.close()
    print(json.dumps({"sent": n, "bytes": n * size}))


if __name__ == "__main__":
    main()
