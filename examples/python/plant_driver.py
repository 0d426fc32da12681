#!/usr/bin/env python3
"""A plant driver in Python: the simulated single-link arm of the stack, written from
docs/driver-contract.md alone. Run it in place of the built-in plant:

    ./launch.sh --plant-cmd "python3 examples/python/plant_driver.py"

Replace SimulatedArm with the code that reads your joint and commands your motor; the
rest is the contract. The conformance suite runs this file in CI.
"""

import argparse
import math
import signal
import sys
import time

import iceoryx2 as iox2

import arm_stack as arm


class SimulatedArm:
    """eq. (1)-(2): I q'' + c0 q' + m g l cos(q) = tau + d(t), I = (4/3) m l^2, RK4 with
    the torque held over the sample and d(t) evaluated at every stage."""

    def __init__(self, scenario):
        p, d, x0 = scenario["plant"], scenario["disturbance"], scenario["initial"]
        self.m, self.l, self.c0, self.g = p["mass_kg"], p["length_m"], p["friction_nm_s_rad"], p["gravity_m_s2"]
        self.inertia = 4.0 / 3.0 * self.m * self.l * self.l
        self.d_amp, self.d_freq = d["amplitude_nm"], d["frequency_rad_s"]
        self.d_step, self.d_step_at = d.get("step_nm", 0.0), d.get("step_at_s", 0.0)
        self.substeps = max(1, int(scenario["simulation"]["rk4_substeps"]))
        self.q, self.w = x0["q_rad"], x0["q_dot_rad_s"]
        self.torque = 0.0

    def name(self):
        return "python simulated arm"

    def activate(self):
        """Tick 0 is next: a real joint enables its torque and arms its watchdog here,
        never before (the start-up wait may last a minute). The model has neither."""

    def read(self, t_s):
        return self.q, self.w

    def write(self, torque_nm):
        self.torque = torque_nm

    def _f(self, t, q, w):
        d = self.d_amp * math.sin(self.d_freq * t)
        if self.d_step != 0.0 and t >= self.d_step_at:
            d += self.d_step
        accel = (self.torque + d - self.c0 * w
                 - self.m * self.g * self.l * math.cos(q)) / self.inertia
        return w, accel

    def advance(self, t_s, h_s):
        dt = h_s / self.substeps
        q, w = self.q, self.w
        for i in range(self.substeps):
            t = t_s + i * dt
            k1q, k1w = self._f(t, q, w)
            k2q, k2w = self._f(t + 0.5 * dt, q + 0.5 * dt * k1q, w + 0.5 * dt * k1w)
            k3q, k3w = self._f(t + 0.5 * dt, q + 0.5 * dt * k2q, w + 0.5 * dt * k2w)
            k4q, k4w = self._f(t + dt, q + dt * k3q, w + dt * k3w)
            q += dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
            w += dt / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
        self.q, self.w = q, w

    def safe_stop(self, reason):
        self.torque = 0.0
        print(f"plant: safe stop ({reason}): torque 0", file=sys.stderr)


class Interrupted(Exception):
    pass


class PeerLost(Exception):
    def __init__(self, peer):
        super().__init__(f"the {peer} left the stack without its end-of-run marker")
        self.peer = peer


class Plant:
    """The plant's side of the contract, for any driver with read/write/advance/safe_stop."""

    def __init__(self, args, driver, scenario):
        self.args, self.driver, self.scenario = args, driver, scenario
        self.clock = args.clock
        self.h = scenario["simulation"]["sample_period_s"]
        self.n = scenario["ticks"]
        self.stop = False
        self.stack = arm.Stack(args.domain, arm.NODE_PLANT, self.clock)
        s = self.stack
        self.state_pub = s.pubsub(arm.PLANT_STATE, arm.PlantState).publisher_builder().create()
        self.state_notify = (
            s.event(arm.PLANT_STATE_NOTIFY).notifier_builder().default_event_id(iox2.EventId.new(arm.EVENT_NEW_SAMPLE)).create()
        )
        self.tick_done = s.event(arm.GATE_TICK_DONE).listener_builder().create()
        self.actuations = (
            s.pubsub(arm.GATE_ACTUATION, arm.GateActuation).subscriber_builder().buffer_size(arm.LOOP_READER_BUFFER).create()
        )
        self.seq = 0
        self.torque = 0.0
        self.received = 0
        self.seq_applied = arm.NO_ACTUATION
        self.next_actuation_seq = 0
        self.fresh = (0, 0)
        self.missed = 0
        self.peer_pids = {}
        self.last_watch = 0.0

    # -- before tick 0 ------------------------------------------------------------------
    def missing_peers(self):
        """Who is not ready yet. The Python bindings give port counts and each service's
        nodes, not which node owns which port, so this checks that the three processes run
        and that the ports they open exist (the Rust plant checks each port's owner)."""
        alive, dead = self.stack.nodes()
        missing = []
        for peer in (arm.NODE_CONTROLLER, arm.NODE_GATE, arm.NODE_MONITOR):
            if peer not in alive:
                missing.append(f"{peer}: {'its process died' if peer in dead else 'not running'}")
        s = self.stack
        state = s.pubsub(arm.PLANT_STATE, arm.PlantState).dynamic_config
        command = s.pubsub(arm.CONTROLLER_COMMAND, arm.ControllerCommand).dynamic_config
        actuation = s.pubsub(arm.GATE_ACTUATION, arm.GateActuation).dynamic_config
        counts = [
            ("readers of arm/plant/state (controller, monitor)", state.number_of_subscribers, 2),
            ("listeners on arm/plant/state/notify (controller)", s.event(arm.PLANT_STATE_NOTIFY).dynamic_config.number_of_listeners, 1),
            ("writer of arm/controller/command (controller)", command.number_of_publishers, 1),
            ("readers of arm/controller/command (gate, monitor)", command.number_of_subscribers, 2),
            ("listeners on arm/controller/command/notify (gate)", s.event(arm.CONTROLLER_COMMAND_NOTIFY).dynamic_config.number_of_listeners, 1),
            ("writer of arm/gate/actuation (gate)", actuation.number_of_publishers, 1),
            ("readers of arm/gate/actuation (plant, monitor)", actuation.number_of_subscribers, 2),
            ("notifier on arm/gate/tick-done (gate)", s.event(arm.GATE_TICK_DONE).dynamic_config.number_of_notifiers, 1),
            # The monitor opens it last, once it knows every peer's process.
            ("reader of arm/plant/fault (monitor)", s.pubsub(arm.PLANT_FAULT, arm.PlantFault).dynamic_config.number_of_subscribers, 1),
        ]
        missing += [f"{what}: {have} of {need}" for what, have, need in counts if have < need]
        if not missing:
            self.peer_pids = {p: alive[p][0] for p in (arm.NODE_CONTROLLER, arm.NODE_GATE)}
        return missing

    def wait_for_peers(self):
        start = time.monotonic()
        while True:
            missing = self.missing_peers()
            if not missing:
                return
            if time.monotonic() - start >= self.args.wait_readers_s:
                raise RuntimeError(
                    f"after waiting {self.args.wait_readers_s:.1f} s (--wait-readers-s) for the stack in domain "
                    f"{self.args.domain!r}, still missing: " + "; ".join(missing))
            self.check_signals()
            time.sleep(0.002)

    # -- every tick -----------------------------------------------------------------------
    def check_signals(self):
        if self.stop:
            raise Interrupted()

    def watch_peers(self):
        """The controller and the gate must stay: without them no torque reaches the arm."""
        now = time.monotonic()
        if now - self.last_watch < 0.02:
            return
        self.last_watch = now
        for peer, pid in self.peer_pids.items():
            if not arm.process_exists(pid):
                raise PeerLost(peer)

    def take_actuations(self):
        """Applies every actuation that arrived, in order; the newest one holds."""
        while True:
            sample = self.actuations.receive()
            if sample is None:
                return
            a = sample.payload().contents
            if a.flags & arm.FLAG_END:
                continue
            if a.seq < self.next_actuation_seq:
                continue  # a duplicate or a replay: never applied twice
            self.next_actuation_seq = a.seq + 1
            self.driver.write(a.u_nm)
            self.torque = a.u_nm
            self.received += 1
            self.seq_applied = a.seq
            self.fresh = (arm.monotonic_ns(), a.state_publish_ns)

    def publish(self, tick, lateness_ns, flags, end=False):
        t_s = tick * self.h
        q, w = self.driver.read(t_s)
        received_ns, answers_ns = self.fresh
        self.fresh = (0, 0)
        sample = arm.PlantState(
            seq=self.seq, tick=tick, t_s=t_s, q_rad=q, q_dot_rad_s=w, torque_applied_nm=self.torque,
            publish_ns=arm.monotonic_ns(), actuations_received=self.received,
            actuation_seq_applied=self.seq_applied, actuation_received_ns=received_ns,
            actuation_answers_ns=answers_ns, lateness_ns=lateness_ns, missed_deadlines=self.missed,
            flags=flags | (arm.FLAG_END if end else 0))
        self.state_pub.loan_uninit().write_payload(sample).send()
        self.state_notify.notify()
        if not end:
            self.seq += 1

    def wait_tick_done(self, last_only):
        deadline = time.monotonic() + self.args.step_timeout_s
        wanted = {arm.EVENT_LAST_TICK_DONE} if last_only else {arm.EVENT_TICK_DONE, arm.EVENT_LAST_TICK_DONE}
        while True:
            try:
                # One activation per event id, however many times it was notified (with a
                # count): the order of arrival is not kept.
                events = self.tick_done.timed_wait(iox2.Duration.from_millis(20))
            except iox2.ListenerWaitError:
                # A signal interrupted the wait; its Python handler has run.
                events = []
            # A stop is looked at on every wake: in the stepped clock every tick is done,
            # and a stop must not wait for the run's end.
            self.check_signals()
            if any(e.id.as_value in wanted for e in events):
                return True
            self.watch_peers()
            if time.monotonic() >= deadline:
                return False

    def run(self):
        self.wait_for_peers()
        # Only now, right before tick 0, may the actuator hold torque.
        self.driver.activate()
        n, h = self.n, self.h
        period_ns = round(h * 1e9)
        tolerance_ns = int(self.args.deadline_tolerance * h * 1e9)
        start_ns = arm.monotonic_ns() + period_ns
        for k in range(n):
            flags = arm.FLAG_LAST_TICK if k + 1 == n else 0
            t = k * h
            if self.clock == "realtime":
                deadline = start_ns + k * period_ns
                wait = (deadline - arm.monotonic_ns()) / 1e9
                if wait > 0:
                    time.sleep(wait)
                lateness = max(0, arm.monotonic_ns() - deadline)
                if lateness > tolerance_ns:
                    self.missed += 1
                self.check_signals()
                self.watch_peers()
                # This driver applies the newest actuation at its tick, like the Rust
                # simulated arm: one sample of delay.
                self.take_actuations()
                self.publish(k, lateness, flags)
            else:
                self.publish(k, 0, flags)
                if not self.wait_tick_done(last_only=False):
                    raise RuntimeError(f"the gate did not finish tick {k} within {self.args.step_timeout_s} s (--step-timeout-s)")
                self.take_actuations()
            self.driver.advance(t, h)
        if self.clock == "realtime" and n > 0:
            if not self.wait_tick_done(last_only=True):
                print(f"plant: warning: the gate did not confirm the last tick within {self.args.step_timeout_s} s", file=sys.stderr)
            self.take_actuations()
        # The end marker: seq = number of data samples sent, the final state, and the
        # count of actuations taken (the monitor compares it with the gate's).
        self.publish(self.seq, 0, 0, end=True)
        print(f"plant: {self.seq} ticks published, {self.received} actuations received, "
              f"{self.missed} missed deadlines ({self.driver.name()})", file=sys.stderr)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description="A plant driver in Python for the arm stack (docs/driver-contract.md).")
    p.add_argument("--config", default="config/paper-tc3.toml", help="scenario file (TOML)")
    p.add_argument("--clock", choices=["realtime", "stepped"], default="realtime")
    p.add_argument("--domain", default="arm", help="iceoryx2 domain: the shared-memory prefix is DOMAIN_")
    # Overrides the launcher passes to every process; the plant uses the ones it needs.
    for flag in ("--tc", "--threshold", "--duration", "--sample-period", "--q0", "--q-dot0"):
        p.add_argument(flag, type=float)
    p.add_argument("--rule")
    p.add_argument("--law")
    p.add_argument("--substeps", type=int)
    p.add_argument("--wait-readers-s", type=float, default=10.0, help="bound on the start-up wait, s")
    p.add_argument("--step-timeout-s", type=float, default=10.0, help="bound on the gate's tick-done, s")
    p.add_argument("--deadline-tolerance", type=float, default=0.5, help="late fraction of h that counts as missed")
    return p.parse_args(argv)


def main(argv=None, make_driver=SimulatedArm, plant_class=Plant):
    args = parse_args(argv)
    try:
        scenario = arm.load_scenario(args.config, vars(args))
    except (OSError, ValueError) as e:
        print(f"plant: error: --config {args.config}: {e}", file=sys.stderr)
        return arm.EXIT_FAILED
    driver = make_driver(scenario)
    plant = None
    code, reason = arm.EXIT_FAILED, "failure"
    try:
        plant = plant_class(args, driver, scenario)

        def on_signal(_signo, _frame):
            plant.stop = True

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        # A closed terminal or a dropped ssh connection: the same safe stop.
        signal.signal(signal.SIGHUP, on_signal)
        plant.run()
        code, reason = arm.EXIT_FINISHED, "end of run"
    except Interrupted:
        code, reason = arm.EXIT_INTERRUPTED, "interrupted"
    except PeerLost as e:
        print(f"plant: stopping: {e}", file=sys.stderr)
        code, reason = arm.EXIT_PEER_LOST[e.peer], str(e)
    except Exception as e:  # every failure ends at the safe stop, with its reason
        print(f"plant: error: {e}", file=sys.stderr)
        reason = f"failure: {e}"
    finally:
        driver.safe_stop(reason)
    return code


if __name__ == "__main__":
    sys.exit(main())
