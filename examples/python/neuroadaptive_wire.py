"""The neuroadaptive wire contract (docs/protocol.md) for Python clients, on the official
`iceoryx2` bindings: the payload layouts as ctypes structures, the service names and the service
settings every client must open with, and the run's iceoryx2 configuration.

A test of the Rust project (tests/protocol_doc.rs) checks these layouts (names, types, offsets,
sizes) and the service names against the schemas of src/wire/samples.rs, so the two cannot drift
apart.
"""

import ctypes
import os
import time

import iceoryx2 as iox2

# Limits of every topic (src/process/bus.rs): they must match, or opening a service fails.
MAX_SUBSCRIBERS = 16
MAX_NODES = 24
SUBSCRIBER_BUFFER = 1024
# What each publisher keeps for a subscriber that connects later (a restarted logger asks for all
# of it); a subscriber here asks for the newest sample only, as the Rust processes but the logger do.
HISTORY = 1024
LATEST_ONLY = 1

# RunState.state values.
RUN_RUNNING = 1
RUN_FINISHED = 2
RUN_DIVERGED = 3
RUN_INTERRUPTED = 4
RUN_FAILED = 5

# Bits of `flags` (src/paper/flags.rs) a controller may set.
FLAG_DIVERGED = 1 << 5
FLAG_INPUT_REJECTED = 1 << 6

READY_LINE = "ready"


class _Payload(ctypes.Structure):
    """A fixed-layout payload; iceoryx2 matches services by `type_name()`, size and alignment."""

    TYPE_NAME = ""

    @classmethod
    def type_name(cls) -> str:
        return cls.TYPE_NAME

    @classmethod
    def copy_from(cls, sample):
        """A private copy of a received sample's payload (the shared-memory slot can go)."""
        copy = cls()
        ctypes.memmove(ctypes.byref(copy), sample.payload_ptr, ctypes.sizeof(cls))
        return copy


# Every sample starts with its tick and its CLOCK_MONOTONIC stamp; poses add a planar pose.
_TICK_AND_STAMP = [("tick", ctypes.c_uint64), ("stamp_ns", ctypes.c_uint64)]
_PLANAR_POSE = [("x", ctypes.c_double), ("y", ctypes.c_double), ("theta", ctypes.c_double)]
_FLAGS_AND_PAD = [("flags", ctypes.c_uint32), ("_pad", ctypes.c_uint32)]


class Pose(_Payload):
    TYPE_NAME = "neuroadaptive.Pose.v1"
    _fields_ = _TICK_AND_STAMP + _PLANAR_POSE + [
        ("command_latency_ns", ctypes.c_uint64),
        ("deadline_misses", ctypes.c_uint64),
    ] + _FLAGS_AND_PAD


class Reference(_Payload):
    TYPE_NAME = "neuroadaptive.Reference.v1"
    _fields_ = _TICK_AND_STAMP + _PLANAR_POSE + [
        ("v", ctypes.c_double),
        ("w", ctypes.c_double),
    ]


class Command(_Payload):
    TYPE_NAME = "neuroadaptive.Command.v1"
    _fields_ = _TICK_AND_STAMP + [
        ("v", ctypes.c_double),
        ("w", ctypes.c_double),
    ] + _FLAGS_AND_PAD


class Status(_Payload):
    TYPE_NAME = "neuroadaptive.Status.v2"
    _fields_ = _TICK_AND_STAMP + [
        ("pose_stamp_ns", ctypes.c_uint64),
        ("e", ctypes.c_double * 3),
        ("v", ctypes.c_double),
        ("w", ctypes.c_double),
        ("p_mean_diag", ctypes.c_double),
        ("weight_min", ctypes.c_double),
        ("weight_max", ctypes.c_double),
        ("tracked_weights", ctypes.c_double * 3),
        ("compute_ns", ctypes.c_uint64),
        ("deferred_ns", ctypes.c_uint64),
        ("rejected_inputs", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("caught_up_ticks", ctypes.c_uint32),
        ("t_hat_over_t", ctypes.c_double * 2),
    ]


class RunState(_Payload):
    TYPE_NAME = "neuroadaptive.RunState.v1"
    _fields_ = [
        ("stamp_ns", ctypes.c_uint64),
        ("last_tick", ctypes.c_uint64),
        ("ticks_planned", ctypes.c_uint64),
        ("deadline_misses", ctypes.c_uint64),
        ("state", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
    ]


# Topic -> (service name, payload type, max publishers).
TOPICS = {
    "pose": ("neuroadaptive/pose", Pose, 1),
    "reference": ("neuroadaptive/reference", Reference, 1),
    # The reference samples reference.horizon_ticks ahead of the newest pose: Reference's layout
    # under its own name (what the project's controller reads, so that a late reference process
    # costs no tick).
    "reference_ahead": ("neuroadaptive/reference_ahead", Reference, 1),
    "command": ("neuroadaptive/command", Command, 1),
    # A standby's commands: Command's layout under its own name (the plant reads them only on a
    # tick whose command is late).
    "standby_command": ("neuroadaptive/standby_command", Command, 1),
    "status": ("neuroadaptive/status", Status, 1),
    "run_state": ("neuroadaptive/run_state", RunState, 1),
}


def monotonic_ns() -> int:
    """CLOCK_MONOTONIC in ns: the clock every stamp of the run is taken on."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def run_config(run: str):
    """The iceoryx2 configuration of run `run`: its own prefix `na_<run>_`, and the root path of
    this user's runs, `/tmp/neuroadaptive-iox2-<uid>/` (the supervisor has created it, 0700)."""
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(f"na_{run}_")
    config.global_cfg.root_path = iox2.Path.new(f"/tmp/neuroadaptive-iox2-{os.geteuid()}/")
    return config


def node(run: str, name: str):
    """A node of the run; signals are left to the program (like the Rust processes)."""
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(name))
        .config(run_config(run))
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )


def _open_topic(node_, topic: str):
    name, payload, max_publishers = TOPICS[topic]
    service_name = iox2.ServiceName.new(name)
    pubsub = (
        node_.service_builder(service_name)
        .publish_subscribe(payload)
        .max_publishers(max_publishers)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .history_size(HISTORY)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .enable_safe_overflow(True)
        .open_or_create()
    )
    event = (
        node_.service_builder(service_name)
        .event()
        .max_notifiers(max_publishers + 1)
        .max_listeners(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
    )
    return pubsub, event, payload


class TopicPublisher:
    """Publishes one topic and wakes its listeners (the event service of the same name)."""

    def __init__(self, node_, topic: str):
        self._pubsub, self._event, self.payload = _open_topic(node_, topic)
        self._publisher = self._pubsub.publisher_builder().create()
        self._notifier = self._event.notifier_builder().create()

    def send(self, sample) -> None:
        self._publisher.send_copy(sample)
        self._notifier.notify()


class TopicSubscriber:
    """Receives one topic; its listener wakes a WaitSet when a sample was published."""

    def __init__(self, node_, topic: str):
        self._pubsub, self._event, self.payload = _open_topic(node_, topic)
        self._subscriber = (
            self._pubsub.subscriber_builder().history_request(LATEST_ONLY).create()
        )
        self.listener = self._event.listener_builder().create()

    def drain_events(self) -> None:
        self.listener.try_wait()

    def receive(self):
        """The next sample (a private copy), or None."""
        sample = self._subscriber.receive()
        if sample is None:
            return None
        return self.payload.copy_from(sample)


def waitset():
    return (
        iox2.WaitSetBuilder.new()
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )


_WIRE_TYPES = {ctypes.c_uint32: "u32", ctypes.c_uint64: "u64", ctypes.c_double: "f64"}


def wire_type(ctype) -> str:
    """A field's type as docs/protocol.md writes it: u64, f64, [f64; 3]."""
    if issubclass(ctype, ctypes.Array):
        return f"[{_WIRE_TYPES[ctype._type_]}; {ctype._length_}]"
    return _WIRE_TYPES[ctype]


def layout(payload) -> dict:
    """Type name, size and fields as [offset, name, type]: what the layout test compares with Rust."""
    fields = [[getattr(payload, name).offset, name, wire_type(ctype)]
              for name, ctype in payload._fields_]
    return {"type_name": payload.TYPE_NAME, "size": ctypes.sizeof(payload), "fields": fields}
