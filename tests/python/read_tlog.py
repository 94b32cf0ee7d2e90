"""Python side of tests/tlog_pymavlink.rs: reads each .tlog given on the command line with
pymavlink, as MAVProxy and mavlogdump.py do, and prints one JSON line per message:
{"file": path, "type": message type, "t": _timestamp in s}. Any exception fails the run."""

import json
import sys

from pymavlink import mavutil


def main() -> None:
    for path in sys.argv[1:]:
        log = mavutil.mavlink_connection(path)
        while True:
            msg = log.recv_match(blocking=False)
            if msg is None:
                break
            print(json.dumps({"file": path, "type": msg.get_type(), "t": msg._timestamp}))
        log.close()


if __name__ == "__main__":
    main()
