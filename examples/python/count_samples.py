#!/usr/bin/env python3
"""Watches a running stack from outside: subscribes to the three data services of a
domain and counts the samples per service until every end-of-run marker has arrived
(or --timeout-s passes), then prints the counts as JSON.

    python3 examples/python/count_samples.py --out out/<domain>      # a launch.sh run
    python3 examples/python/count_samples.py --domain arm --clock stepped

Start it before the run: a reader that joins late misses what was sent before it came
(the services keep no history). In the stepped clock the stack waits for slow readers,
so this one drains its queues every millisecond.
"""

import argparse
import json
import os
import sys
import time
import tomllib

import iceoryx2 as iox2

import arm_stack as arm

SERVICES = [
    (arm.PLANT_STATE, arm.PlantState),
    (arm.CONTROLLER_COMMAND, arm.ControllerCommand),
    (arm.GATE_ACTUATION, arm.GateActuation),
]


def domain_of(out_dir):
    """The domain named by a run's config/iceoryx2.toml (its prefix without the '_')."""
    with open(os.path.join(out_dir, "config", "iceoryx2.toml"), "rb") as f:
        prefix = tomllib.load(f)["global"]["prefix"]
    return prefix[:-1] if prefix.endswith("_") else prefix


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--domain", help="the stack's iceoryx2 domain")
    where.add_argument("--out", help="a launch.sh records directory (reads its config/iceoryx2.toml)")
    p.add_argument("--clock", choices=["realtime", "stepped"], default="realtime",
                   help="the stack's clock (its services' overflow policy)")
    p.add_argument("--timeout-s", type=float, default=60.0, help="give up after this long, s")
    args = p.parse_args()
    domain = args.domain or domain_of(args.out)
    stack = arm.Stack(domain, "outside-reader", args.clock)
    readers = [(name, stack.pubsub(name, t).subscriber_builder().buffer_size(arm.MAX_READER_BUFFER).create())
               for name, t in SERVICES]
    counts = {name: {"received": 0, "sent": None} for name, _ in SERVICES}
    print(f"count_samples: reading domain {domain}", file=sys.stderr, flush=True)
    deadline = time.monotonic() + args.timeout_s
    while time.monotonic() < deadline:
        for name, sub in readers:
            while (sample := sub.receive()) is not None:
                s = sample.payload().contents
                if s.flags & arm.FLAG_END:
                    counts[name]["sent"] = s.seq
                else:
                    counts[name]["received"] += 1
        if all(c["sent"] is not None for c in counts.values()):
            break
        time.sleep(0.001)
    print(json.dumps(counts))
    return 0 if all(c["sent"] is not None for c in counts.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
