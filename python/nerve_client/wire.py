"""ctypes mirrors of nerve's client wire types (crates/ipc/src/wire.rs), under the same
iceoryx2 type names, and the codes they carry. crates/ipc/tests/python_mirror.rs checks
every field's offset and size and every code against the Rust side, so a change on one side
that the other lacks fails a test.
"""
import ctypes

MAX_JOINTS = 8
MAX_WAYPOINTS = 16
NAME_BYTES = 32

# nerve_motion::CommandKind
CLAIM, RELEASE, KEEP_ALIVE, MOVE, WAYPOINTS, SERVO, TRAJECTORY, HOLD = range(1, 9)
KINDS = ["claim", "release", "keep_alive", "move", "waypoints", "servo", "trajectory", "hold"]
# ReplySample.result
QUEUED, STARTED, GRANTED, RELEASED, REFUSED = range(1, 6)
# StatusSample.flags
SAFE_STOP, ENDING, DONE = 1, 2, 4
# CommandSample.space
JOINT_SPACE, TASK_SPACE = 0, 1
# CommandSample.derivatives
HAS_VELOCITY, HAS_ACCELERATION = 1, 2
# StatusSample.at_seq: start as soon as the loop takes it
ASAP = 2**64 - 1

PHASES = ["not_started", "approach", "trajectory", "move", "waypoints", "servo", "stopping", "held"]
REASONS = {
    1: "not_owner", 2: "held_by_other", 3: "wrong_dimension", 4: "non_finite",
    5: "outside_joint_limits", 6: "unreachable", 7: "bad_scaling", 8: "unsupported",
    9: "too_many_points", 10: "no_points", 11: "velocity_outside_limits", 12: "cannot_plan",
    13: "stale", 14: "busy", 15: "stopped", 16: "late", 17: "unknown_kind",
    18: "no_trajectory", 19: "too_many_clients", 20: "acceleration_outside_limits",
    21: "superseded",
}

u64, u32, f64 = ctypes.c_uint64, ctypes.c_uint32, ctypes.c_double
joints = f64 * MAX_JOINTS
name = ctypes.c_uint8 * NAME_BYTES


class CommandSample(ctypes.Structure):
    _fields_ = [
        ("client", u64),
        ("seq", u64),
        ("id", u64),
        ("sent_ns", u64),
        ("at_seq", u64),
        ("kind", u32),
        ("space", u32),
        ("count", u32),
        ("points", u32),
        ("velocity_scaling", f64),
        ("acceleration_scaling", f64),
        ("derivatives", u32),
        ("pid", u32),
        ("name", name),
        ("values", f64 * (MAX_WAYPOINTS * MAX_JOINTS)),
        ("velocity", joints),
        ("acceleration", joints),
    ]

    @staticmethod
    def type_name() -> str:
        return "nerve::CommandSample"


class ReplySample(ctypes.Structure):
    _fields_ = [
        ("client", u64),
        ("id", u64),
        ("index", u64),
        ("t_ns", u64),
        ("result", u32),
        ("reason", u32),
        ("index_of", u32),
        ("holder_pid", u32),
        ("value", f64),
        ("bound", f64),
        ("seq", u64),
        ("holder", u64),
        ("holder_name", name),
    ]

    @staticmethod
    def type_name() -> str:
        return "nerve::ReplySample"


class StatusSample(ctypes.Structure):
    _fields_ = [
        ("seq", u64),
        ("index", u64),
        ("t_ns", u64),
        ("command", u64),
        ("command_client", u64),
        ("owner", u64),
        ("joints", u32),
        ("dim", u32),
        ("phase", u32),
        ("flags", u32),
        ("kind", u32),
        ("owner_pid", u32),
        ("space", u32),
        ("reserved", u32),
        ("progress", f64),
        ("error", f64),
        ("accepted", u64),
        ("refused", u64),
        ("stale", u64),
        ("lost", u64),
        ("last_sent_ns", u64),
        ("last_brokered_ns", u64),
        ("last_taken_ns", u64),
        ("q", joints),
        ("dq", joints),
        ("p", joints),
        ("ref_p", joints),
        ("ref_v", joints),
        ("ref_a", joints),
        ("tau", joints),
        ("owner_name", name),
    ]

    @staticmethod
    def type_name() -> str:
        return "nerve::StatusSample"


MIRRORS = [CommandSample, ReplySample, StatusSample]


def layout():
    """Every mirror as {type name: {"size": bytes, "fields": [[field, offset, size], ...]}}."""
    return {
        t.type_name(): {
            "size": ctypes.sizeof(t),
            "fields": [[f, getattr(t, f).offset, getattr(t, f).size] for f, _ in t._fields_],
        }
        for t in MIRRORS
    }


def codes():
    """Every code this module knows, by name, for the test against the Rust side."""
    return {
        "kinds": {name: code for code, name in enumerate(KINDS, start=1)},
        "reasons": {name: code for code, name in REASONS.items()},
        "phases": {name: code for code, name in enumerate(PHASES)},
        "results": {"queued": QUEUED, "started": STARTED, "granted": GRANTED,
                    "released": RELEASED, "refused": REFUSED},
        "flags": {"safe_stop": SAFE_STOP, "ending": ENDING, "done": DONE},
        "derivatives": {"velocity": HAS_VELOCITY, "acceleration": HAS_ACCELERATION},
        "spaces": {"joint": JOINT_SPACE, "task": TASK_SPACE},
        "asap": ASAP,
        "sizes": {"max_joints": MAX_JOINTS, "max_waypoints": MAX_WAYPOINTS,
                  "name_bytes": NAME_BYTES},
    }


def text(raw) -> str:
    """A NUL-padded name as text."""
    return bytes(raw).split(b"\0", 1)[0].decode("utf-8", "replace")
