#!/usr/bin/env python3
"""Posts a new trajectory to a running stack from Python, as `arm goto` does: go to
--to Q rad and hold it, reached --in S seconds after the post takes effect (at the
tick the controller takes it). Prints the controller's answer; exit 0 accepted,
2 refused, 1 no answer.

    target/py-venv/bin/python examples/python/post_trajectory.py --domain arm --to 0.6 --in 2
"""

import argparse
import os
import sys
import time

import arm_stack as arm


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--domain", default="arm", help="the running stack's iceoryx2 domain")
    p.add_argument("--to", type=float, required=True, help="the target, rad")
    p.add_argument("--in", dest="in_s", type=float, required=True, help="reach it this many s after the start")
    p.add_argument("--wait-s", type=float, default=3.0, help="how long to wait for the answer, s")
    args = p.parse_args()
    stack = arm.Stack(args.domain, "python-poster", "realtime")
    # The answers first, so the one to this post cannot be missed.
    answers = stack.off_loop(arm.REFERENCE_NOTICE, arm.ReferenceNotice).subscriber_builder() \
        .buffer_size(arm.OFF_LOOP_READER_BUFFER).create()
    posts = stack.off_loop(arm.TRAJECTORY_POST, arm.TrajectoryPost, arm.POST_PUBLISHERS).publisher_builder().create()
    writer = (os.getpid() << 32) | (arm.monotonic_ns() & 0xFFFFFFFF)
    post = arm.TrajectoryPost(seq=0, writer=writer, n_points=1, flags=arm.POST_ON_RECEIPT,
                              publish_ns=arm.monotonic_ns())
    post.points[0] = arm.PostPoint(t_s=args.in_s, q_rad=args.to)
    posts.loan_uninit().write_payload(post).send()
    deadline = time.monotonic() + args.wait_s
    while time.monotonic() < deadline:
        # The controller's answers wake no one: polled.
        while (sample := answers.receive()) is not None:
            n = sample.payload().contents
            if n.post.writer != writer:
                continue
            if n.verdict == 0:
                print(f"accepted at tick {n.tick} (t = {n.t_s:.3f} s): y_d reaches {args.to} rad "
                      f"at t = {n.end_s:.3f} s")
                return 0
            print(f"refused at tick {n.tick} (t = {n.t_s:.3f} s): {arm.REFUSALS[n.verdict - 1]}")
            return 2
        time.sleep(0.005)
    print(f"post_trajectory: no answer from the controller in domain {args.domain} within {args.wait_s} s",
          file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
