"""The stack's contract in Python (docs/driver-contract.md): sample layouts, service
names and QoS, event ids, node names, exit statuses, the domain rule and the scenario
file. Shared by the example driver (plant_driver.py) and the outside reader
(count_samples.py). Needs the iceoryx2 Python package, version 0.10.
"""

import ctypes
import math
import os
import time
import tomllib

import iceoryx2 as iox2

# Services (protocol::services).
PLANT_STATE = "arm/plant/state"
PLANT_STATE_NOTIFY = "arm/plant/state/notify"
CONTROLLER_COMMAND = "arm/controller/command"
CONTROLLER_COMMAND_NOTIFY = "arm/controller/command/notify"
GATE_ACTUATION = "arm/gate/actuation"
GATE_ACTUATION_NOTIFY = "arm/gate/actuation/notify"
GATE_TICK_DONE = "arm/gate/tick-done"
PLANT_FAULT = "arm/plant/fault"

# Event ids.
EVENT_NEW_SAMPLE = 1
EVENT_TICK_DONE = 2
EVENT_LAST_TICK_DONE = 3

# Quality of service every process opens the pub-sub services with.
MAX_READER_BUFFER = 2048
LOOP_READER_BUFFER = 256
OFF_LOOP_READER_BUFFER = 256  # live trajectories: the posts and the controller's answers
MAX_PUBLISHERS = 2
MAX_SUBSCRIBERS = 8
HISTORY_SIZE = 0

# Node names.
NODE_PLANT, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR = "plant", "controller", "gate", "monitor"

# Flags.
FLAG_LAST_TICK = 1
FLAG_END = 2
FLAG_REJECTED = 4  # command: the controller rejected the state
FLAG_SAFE_ACTION = 8  # actuation: the gate's safe action after consecutive rejects
NO_ACTUATION = 2**64 - 1  # actuation_seq_applied before the first actuation

# Exit statuses.
EXIT_FINISHED, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 130
EXIT_PEER_LOST = {NODE_PLANT: 3, NODE_CONTROLLER: 4, NODE_GATE: 5, NODE_MONITOR: 6}


class PlantState(ctypes.Structure):
    """arm/plant/state, 152 bytes, align 8, native byte order.

    The fields after `flags` record, for replay, what a simulated plant integrated over
    the interval before the sample (flag 64); a driver that is not a simulation leaves
    them zero."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("tick", ctypes.c_uint64),
        ("t_s", ctypes.c_double),
        ("q_rad", ctypes.c_double),
        ("q_dot_rad_s", ctypes.c_double),
        ("torque_applied_nm", ctypes.c_double),
        ("publish_ns", ctypes.c_uint64),
        ("actuations_received", ctypes.c_uint64),
        ("actuation_seq_applied", ctypes.c_uint64),
        ("actuation_received_ns", ctypes.c_uint64),
        ("actuation_answers_ns", ctypes.c_uint64),
        ("lateness_ns", ctypes.c_uint64),
        ("missed_deadlines", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("interval_switches", ctypes.c_uint32),
        ("switch_offset_ns", ctypes.c_uint64 * 2),
        ("interval_torque_nm", ctypes.c_double),
        ("switch_torque_nm", ctypes.c_double * 2),
    ]

    @staticmethod
    def type_name():
        return "ArmPlantState"


class ControllerCommand(ctypes.Structure):
    """arm/controller/command, 104 bytes, align 8."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("tick", ctypes.c_uint64),
        ("t_s", ctypes.c_double),
        ("psi_nm", ctypes.c_double),
        ("z1_rad", ctypes.c_double),
        # The law's three diagnostics (protocol/src/law.rs); the paper's: z2, alpha1, theta_hat.
        ("slots", ctypes.c_double * 3),
        ("yd_rad", ctypes.c_double),
        ("yd_dot_rad_s", ctypes.c_double),
        ("state_publish_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("reject_reason", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "ArmControllerCommand"


class GateActuation(ctypes.Structure):
    """arm/gate/actuation, 64 bytes, align 8."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("tick", ctypes.c_uint64),
        ("t_s", ctypes.c_double),
        ("u_nm", ctypes.c_double),
        ("event_index", ctypes.c_uint64),
        ("state_publish_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "ArmGateActuation"


assert ctypes.sizeof(PlantState) == 152 and ctypes.sizeof(ControllerCommand) == 104
assert ctypes.sizeof(GateActuation) == 64


class PlantFault(ctypes.Structure):
    """arm/plant/fault, 72 bytes, align 8, native byte order."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("tick", ctypes.c_uint64),
        ("t_s", ctypes.c_double),
        ("detected_after_ns", ctypes.c_uint64),
        ("torque_held_nm", ctypes.c_double),
        ("safe_torque_nm", ctypes.c_double),
        ("publish_ns", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("process", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "ArmPlantFault"


# Live trajectories (protocol::live): any process posts, the controller answers.
TRAJECTORY_POST = "arm/reference/post"
REFERENCE_NOTICE = "arm/controller/reference"
POST_PUBLISHERS = 8  # writers allowed on arm/reference/post
POST_POINTS = 16
POST_ON_RECEIPT = 256  # take effect at the tick the controller takes the post
POST_WITH_RATES = 512  # every point gives its velocity and acceleration
# The refusal names by their codes (verdict 1 to 8; 0 is accepted).
REFUSALS = ["point-count", "non-finite", "times-not-increasing", "in-the-past", "too-often",
            "second-writer", "out-of-limits", "not-at-rest"]


class PostPoint(ctypes.Structure):
    """One point of a post, 32 bytes: its time from the post's start and where y_d is then."""

    _fields_ = [
        ("t_s", ctypes.c_double),
        ("q_rad", ctypes.c_double),
        ("q_dot_rad_s", ctypes.c_double),
        ("q_ddot_rad_s2", ctypes.c_double),
    ]

    @staticmethod
    def type_name():
        return "ArmPostPoint"


class TrajectoryPost(ctypes.Structure):
    """arm/reference/post, 552 bytes, align 8."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("writer", ctypes.c_uint64),
        ("start_s", ctypes.c_double),
        ("points", PostPoint * POST_POINTS),
        ("publish_ns", ctypes.c_uint64),
        ("n_points", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "ArmTrajectoryPost"


class ReferenceNotice(ctypes.Structure):
    """arm/controller/reference, 616 bytes, align 8: the controller's answer to a post."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("tick", ctypes.c_uint64),
        ("t_s", ctypes.c_double),
        ("start_s", ctypes.c_double),
        ("end_s", ctypes.c_double),
        ("unread", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("verdict", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("post", TrajectoryPost),
    ]

    @staticmethod
    def type_name():
        return "ArmReferenceNotice"


assert ctypes.sizeof(TrajectoryPost) == 552 and ctypes.sizeof(ReferenceNotice) == 616


def domain_config(domain):
    """The iceoryx2 config of a domain: the prefix `<domain>_`."""
    cfg = iox2.config.default()
    cfg.global_cfg.prefix = iox2.FileName.new(domain + "_")
    return cfg


def monotonic_ns():
    """CLOCK_MONOTONIC, ns: the clock of every timestamp in a sample."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class Stack:
    """A node in a domain, with the stack's QoS for the clock ("stepped" or "realtime")."""

    def __init__(self, domain, node_name, clock):
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        self.config = domain_config(domain)
        self.clock = clock
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(node_name))
            .config(self.config)
            .create(iox2.ServiceType.Ipc)
        )

    def pubsub(self, name, payload):
        return (
            self.node.service_builder(iox2.ServiceName.new(name))
            .publish_subscribe(payload)
            # Stepped: nothing may be lost, writers wait. Realtime: the loop never waits.
            .enable_safe_overflow(self.clock == "realtime")
            .subscriber_max_buffer_size(MAX_READER_BUFFER)
            .history_size(HISTORY_SIZE)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .open_or_create()
        )

    def off_loop(self, name, payload, publishers=MAX_PUBLISHERS):
        """A service off the control loop (live trajectories): it always drops a slow
        reader's oldest samples, in both clocks, so no poster holds anything up."""
        return (
            self.node.service_builder(iox2.ServiceName.new(name))
            .publish_subscribe(payload)
            .enable_safe_overflow(True)
            .subscriber_max_buffer_size(OFF_LOOP_READER_BUFFER)
            .history_size(HISTORY_SIZE)
            .max_publishers(publishers)
            .max_subscribers(MAX_SUBSCRIBERS)
            .open_or_create()
        )

    def event(self, name):
        return self.node.service_builder(iox2.ServiceName.new(name)).event().open_or_create()

    def nodes(self):
        """{name: [pid, ...]} of the domain's alive nodes, and the names of dead ones."""
        alive, dead = {}, set()
        for state in iox2.Node.list(iox2.ServiceType.Ipc, self.config):
            details = state._0.details if hasattr(state._0, "details") else None
            if details is None:
                continue
            name = details.name.as_str()
            if isinstance(state, iox2.NodeState.Alive):
                alive.setdefault(name, []).append(details.process_id)
            elif isinstance(state, iox2.NodeState.Dead):
                dead.add(name)
        return alive, dead


def process_exists(pid):
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


# The scenario file: the keys a plant reads, with the defaults the Rust loader uses.
DEFAULTS = {
    "plant": {"mass_kg": 1.0, "length_m": 0.5, "friction_nm_s_rad": 1.0, "gravity_m_s2": 9.8},
    "disturbance": {"amplitude_nm": 1.0, "frequency_rad_s": 1.0},
    "initial": {"q_rad": 1.0, "q_dot_rad_s": 1.5},
    "simulation": {"sample_period_s": 0.001, "rk4_substeps": 10, "duration_s": 20.0},
}

# Command-line overrides the launcher passes: flag -> (section, key).
OVERRIDES = {
    "duration": ("simulation", "duration_s"),
    "sample_period": ("simulation", "sample_period_s"),
    "substeps": ("simulation", "rk4_substeps"),
    "q0": ("initial", "q_rad"),
    "q_dot0": ("initial", "q_dot_rad_s"),
}


def load_scenario(path, overrides):
    """Reads the scenario TOML, fills the defaults and applies the overrides."""
    with open(path, "rb") as f:
        raw = tomllib.load(f)
    scenario = {section: dict(values) for section, values in DEFAULTS.items()}
    for section, values in raw.items():
        if isinstance(values, dict) and section in scenario:
            scenario[section].update(values)
    for flag, (section, key) in OVERRIDES.items():
        value = overrides.get(flag)
        if value is not None:
            scenario[section][key] = value
    sim = scenario["simulation"]
    h = sim["sample_period_s"]
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"simulation.sample_period_s = {h}: must be a positive number of seconds")
    scenario["ticks"] = round(sim["duration_s"] / h)
    return scenario
