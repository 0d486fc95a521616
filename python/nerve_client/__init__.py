"""Command a running nerve cell from Python.

The same client as the Rust crate nerve-client, on PyPI's iceoryx2 0.9.3 (the version nerve
pins) for the cell's own user, or on the cell's Unix socket for a member of its
``commands.group``::

    from nerve_client import Client
    cell = Client.connect("paper-two-link", name="my-script")
    cell.claim()
    cell.move_to(task=[0.9, 1.1]).wait(timeout=5.0)
    cell.release()

Control is kept by the program's own calls (every command, and the keep-alives that
``keep_alive``, ``wait`` and ``state`` send when one is due): a program that stops calling
for ``commands.client_timeout_ms`` loses control and the cell holds, as when it dies.
"""
import ctypes
import os
import socket as _socket
import struct
import time

from . import wire
from .wire import CommandSample, ReplySample, StatusSample

__all__ = ["Client", "Error", "Refused", "Status", "wire"]

KEEP_ALIVE_S = 0.025


class Error(Exception):
    """Something the cell did not do: not there, another cell, no room, no answer in time."""


class Refused(Error):
    """The cell refused a request: ``reason`` (a name), its numbers, and the holder of control
    when that is the reason."""

    def __init__(self, reply):
        self.reason = wire.REASONS.get(reply.reason, f"code {reply.reason}")
        self.index, self.value, self.bound = reply.index_of, reply.value, reply.bound
        self.holder = None
        message = f"refused ({self.reason}): index {self.index}, value {self.value}, bound {self.bound}"
        if self.reason == "held_by_other":
            self.holder = (wire.text(reply.holder_name), reply.holder_pid, reply.holder)
            message = f"refused (held_by_other): held by {self.holder[0]} (pid {self.holder[1]})"
        super().__init__(message)


class Status:
    """The cell's newest status (a StatusSample, with names)."""

    def __init__(self, raw):
        self.raw = raw

    @property
    def seq(self):
        return self.raw.seq

    @property
    def q(self):
        return list(self.raw.q[: self.raw.joints])

    @property
    def dq(self):
        return list(self.raw.dq[: self.raw.joints])

    @property
    def space(self):
        """The controller's space, "joint" or "task": that of position and reference, and
        the one a servo target's velocity and acceleration must be given in."""
        return "task" if self.raw.space == wire.TASK_SPACE else "joint"

    @property
    def position(self):
        return list(self.raw.p[: self.raw.dim])

    @property
    def reference(self):
        return list(self.raw.ref_p[: self.raw.dim])

    @property
    def phase(self):
        p = self.raw.phase
        return wire.PHASES[p] if p < len(wire.PHASES) else f"phase {p}"

    @property
    def command(self):
        return self.raw.command

    @property
    def done(self):
        return bool(self.raw.flags & wire.DONE)

    @property
    def holder(self):
        if self.raw.owner == 0:
            return None
        return (wire.text(self.raw.owner_name), self.raw.owner_pid, self.raw.owner)

    def __repr__(self):
        return (f"Status(seq={self.seq}, phase={self.phase}, command={self.command}, "
                f"done={self.done}, q={self.q}, reference={self.reference})")


def _now_ns():
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class _Shared:
    """iceoryx2: the cell's command, command-ready, status and reply services."""

    def __init__(self, namespace, fingerprint, commanding):
        import iceoryx2 as iox

        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        self.iox = iox
        self.node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(f"nerve-py-client-{os.getpid()}-{namespace}"))
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )

        def open_raw(topic, payload):
            builder = self.node.service_builder(
                iox.ServiceName.new(f"nerve/{namespace}/{topic}")
            ).publish_subscribe(payload)
            if fingerprint is None:
                return builder.open()
            verifier = iox.AttributeVerifier.new().require(
                iox.AttributeKey.new("nerve.fingerprint"),
                iox.AttributeValue.new(f"{fingerprint:016x}"),
            )
            return builder.open_with_attributes(verifier)

        def explain(topic, e):
            text = str(e)
            if "DoesNotExist" in text:
                return Error(f"no cell in namespace {namespace}: nothing serves its commands")
            if "IncompatibleAttributes" in text:
                return Error(
                    f"namespace {namespace} runs another cell (its fingerprint is not {fingerprint:016x})"
                )
            return Error(f"cannot open nerve/{namespace}/{topic}: {text}")

        def service(topic, payload):
            try:
                return open_raw(topic, payload)
            except iox.PublishSubscribeOpenError as e:
                raise explain(topic, e) from e

        self.status_service = service("status", StatusSample)
        self.reply_service = service("reply", ReplySample)
        try:
            self.status = self.status_service.subscriber_builder().buffer_size(512).create()
            self.replies = self.reply_service.subscriber_builder().buffer_size(512).create()
        except iox.SubscriberCreateError as e:
            raise Error(f"the cell in namespace {namespace} serves no more clients "
                        f"(commands.max_clients): {e}") from e
        self.publisher = None
        self.notifier = None
        if commanding:
            # The first free command slot (one publisher each, read by the broker in turn).
            slot = 0
            while self.publisher is None:
                try:
                    command_service = open_raw(f"command-{slot}", CommandSample)
                except iox.PublishSubscribeOpenError as e:
                    if "DoesNotExist" in str(e) and slot > 0:
                        raise Error(f"the cell in namespace {namespace} serves no more clients "
                                    f"(commands.max_clients): every command slot is taken") from e
                    if "ExceedsMaxNumberOfNodes" in str(e):
                        slot += 1
                        continue
                    raise explain(f"command-{slot}", e) from e
                try:
                    self.publisher = command_service.publisher_builder().create()
                    self.command_service = command_service
                except iox.PublisherCreateError:
                    del command_service
                    slot += 1
            ready = self.node.service_builder(
                iox.ServiceName.new(f"nerve/{namespace}/command-ready")
            ).event()
            self.ready_service = ready.open()
            try:
                self.notifier = self.ready_service.notifier_builder().create()
            except iox.NotifierCreateError as e:
                raise Error(f"the cell in namespace {namespace} serves no more clients "
                            f"(commands.max_clients): {e}") from e

    def send(self, command):
        self.publisher.send_copy(command)
        self.notifier.notify()

    def receive(self):
        newest, replies = None, []
        while True:
            sample = self.status.receive()
            if sample is None:
                break
            newest = StatusSample.from_buffer_copy(sample.payload().contents)
            del sample
        while True:
            sample = self.replies.receive()
            if sample is None:
                break
            replies.append(ReplySample.from_buffer_copy(sample.payload().contents))
            del sample
        return newest, replies

    def close(self):
        for name in ("notifier", "publisher", "replies", "status", "ready_service",
                     "command_service", "reply_service", "status_service", "node"):
            if hasattr(self, name):
                delattr(self, name)


class _Socket:
    """The cell's Unix socket: frames of (tag u32, length u32, sample bytes)."""

    TAG_STATUS, TAG_REPLY, TAG_COMMAND, TAG_REFUSED = 1, 2, 3, 4

    def __init__(self, path):
        self.sock = _socket.socket(_socket.AF_UNIX, _socket.SOCK_SEQPACKET)
        try:
            self.sock.connect(path)
        except FileNotFoundError as e:
            raise Error(f"no cell at {path}") from e
        except PermissionError as e:
            raise Error(f"{path}: permission denied (the socket admits the cell's commands.group only)") from e
        self.sock.setblocking(False)
        time.sleep(0.05)
        self.receive()

    def send(self, command):
        payload = bytes(command)
        self.sock.send(struct.pack("<II", self.TAG_COMMAND, len(payload)) + payload)

    def receive(self):
        newest, replies = None, []
        while True:
            try:
                message = self.sock.recv(4096)
            except BlockingIOError:
                return newest, replies
            if not message:
                raise Error("the cell closed the connection")
            tag, length = struct.unpack_from("<II", message)
            payload = message[8 : 8 + length]
            if tag == self.TAG_STATUS and length == ctypes.sizeof(StatusSample):
                newest = StatusSample.from_buffer_copy(payload)
            elif tag == self.TAG_REPLY and length == ctypes.sizeof(ReplySample):
                replies.append(ReplySample.from_buffer_copy(payload))
            elif tag == self.TAG_REFUSED:
                raise Error(payload.decode("utf-8", "replace"))

    def close(self):
        self.sock.close()


class Pending:
    """A motion the cell took: ``wait`` for it to be done."""

    def __init__(self, client, id):
        self.client, self.id = client, id

    def wait(self, timeout=10.0):
        c = self.client
        until = time.monotonic() + timeout
        # The tick the loop started it at: the status and the replies travel apart, so a
        # status of an earlier tick (the motion it replaced still active) can come after the
        # reply and says nothing of this motion.
        started_seq = None
        while True:
            c._pump()
            for r in list(c._replies):
                if r.id == self.id:
                    c._replies.remove(r)
                    if r.result == wire.REFUSED:
                        raise Refused(r)
                    if r.result == wire.STARTED:
                        started_seq = r.seq
            s = c._latest
            started = started_seq is not None and s is not None and s.seq >= started_seq
            if s is not None:
                ours = s.command == self.id and s.command_client == c.id
                if started and ours and s.flags & wire.DONE:
                    return Status(s)
                if started and not ours and s.command != 0:
                    raise Error(f"replaced by command {s.command} before it was done")
                if s.flags & wire.SAFE_STOP or (s.flags & wire.ENDING and not ours):
                    raise Error("the cell ended its run or stopped first")
            if time.monotonic() > until:
                raise Error("the motion was not done in time")
            c._keep_alive_if_due()
            time.sleep(0.0005)


class Client:
    """One client of one cell."""

    def __init__(self, link, name):
        self._link = link
        self.id = int.from_bytes(os.urandom(8), "little") | 1
        self._seq = 0
        self._next_id = 1
        self._name = name.encode()[: wire.NAME_BYTES]
        self._latest = None
        self._replies = []
        self.in_control = False
        self._last_sent = time.monotonic()

    @classmethod
    def connect(cls, namespace, name="python", fingerprint=None, commanding=True):
        """Joins the cell in ``namespace`` over iceoryx2 (as the cell's own user); with
        ``fingerprint``, only that cell (another is refused)."""
        return cls(_Shared(namespace, fingerprint, commanding), name)

    @classmethod
    def read_only(cls, namespace):
        return cls(_Shared(namespace, None, False), "")

    @classmethod
    def connect_socket(cls, path, name="python"):
        """Joins a cell through its Unix socket (a member of its commands.group)."""
        return cls(_Socket(path), name)

    def close(self):
        self._link.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _pump(self):
        newest, replies = self._link.receive()
        if newest is not None:
            self._latest = newest
        self._replies.extend(r for r in replies if r.client == self.id)

    def _send(self, kind, space=0, points=(), velocity=None, acceleration=None,
              velocity_scaling=1.0, acceleration_scaling=1.0, at_seq=wire.ASAP):
        c = CommandSample()
        c.client, c.seq, c.id = self.id, self._seq, self._next_id
        self._next_id += 1
        c.kind, c.space, c.pid = kind, space, os.getpid()
        c.sent_ns, c.at_seq = _now_ns(), at_seq
        c.velocity_scaling, c.acceleration_scaling = velocity_scaling, acceleration_scaling
        ctypes.memmove(c.name, self._name, len(self._name))
        points = [list(p) for p in points]
        count = len(points[0]) if points else 0
        if len(points) > wire.MAX_WAYPOINTS or count > wire.MAX_JOINTS:
            raise ValueError(f"{len(points)} points of {count} values: at most "
                             f"{wire.MAX_WAYPOINTS} points of {wire.MAX_JOINTS}")
        if any(len(p) != count for p in points):
            raise ValueError("every point needs the same number of values")
        for name, values in (("velocity", velocity), ("acceleration", acceleration)):
            if values is not None and len(values) != count:
                raise ValueError(f"the {name} has {len(values)} values, the target {count}")
        c.points = len(points)
        c.count = len(points[0]) if points else 0
        for i, p in enumerate(points):
            for j, v in enumerate(p):
                c.values[i * c.count + j] = v
        for values, into, bit in ((velocity, c.velocity, wire.HAS_VELOCITY),
                                  (acceleration, c.acceleration, wire.HAS_ACCELERATION)):
            if values is not None:
                c.derivatives |= bit
                for j, v in enumerate(values):
                    into[j] = v
        self._link.send(c)
        self._seq += 1
        self._last_sent = time.monotonic()
        return c.id

    def _keep_alive_if_due(self):
        if self.in_control and time.monotonic() - self._last_sent >= KEEP_ALIVE_S:
            self._send(wire.KEEP_ALIVE)

    def _reply(self, id, wanted, timeout=1.0):
        until = time.monotonic() + timeout
        while True:
            self._pump()
            for r in list(self._replies):
                if r.id == id and (r.result == wanted or r.result == wire.REFUSED):
                    self._replies.remove(r)
                    if r.result == wire.REFUSED:
                        raise Refused(r)
                    return r
            if time.monotonic() > until:
                raise Error("no answer from the cell in time")
            self._keep_alive_if_due()
            time.sleep(0.0002)

    def status(self):
        """The newest status, or None before the first."""
        self._pump()
        self._keep_alive_if_due()
        return Status(self._latest) if self._latest is not None else None

    def state(self, timeout=1.0):
        """The newest status, waiting up to ``timeout`` s for the first."""
        until = time.monotonic() + timeout
        while True:
            s = self.status()
            if s is not None:
                return s
            if time.monotonic() > until:
                raise Error("no status from the cell in time")
            time.sleep(0.0005)

    def keep_alive(self):
        self._send(wire.KEEP_ALIVE)
        self._pump()

    def claim(self, timeout=1.0):
        self._reply(self._send(wire.CLAIM), wire.GRANTED, timeout)
        self.in_control = True

    def release(self):
        self.in_control = False
        self._reply(self._send(wire.RELEASE), wire.RELEASED)

    def _motion(self, kind, **kw):
        id = self._send(kind, **kw)
        self._reply(id, wire.QUEUED)
        return Pending(self, id)

    def move_to(self, joints=None, task=None, velocity_scaling=1.0, acceleration_scaling=1.0):
        space, target = (wire.JOINT_SPACE, joints) if joints is not None else (wire.TASK_SPACE, task)
        return self._motion(wire.MOVE, space=space, points=[target],
                            velocity_scaling=velocity_scaling,
                            acceleration_scaling=acceleration_scaling)

    def waypoints(self, joints=None, task=None, velocity_scaling=1.0, acceleration_scaling=1.0):
        space, points = (wire.JOINT_SPACE, joints) if joints is not None else (wire.TASK_SPACE, task)
        return self._motion(wire.WAYPOINTS, space=space, points=points,
                            velocity_scaling=velocity_scaling,
                            acceleration_scaling=acceleration_scaling)

    def servo(self, joints=None, task=None, velocity=None, acceleration=None):
        """The newest of a stream of targets on a path, with the path's velocity and
        acceleration there where given (in the cell's space): the cell carries each on along
        them to the tick it takes it and meets the path a lookahead on, so with both the
        reference follows the path itself. Does not wait."""
        space, target = (wire.JOINT_SPACE, joints) if joints is not None else (wire.TASK_SPACE, task)
        self._send(wire.SERVO, space=space, points=[target], velocity=velocity,
                   acceleration=acceleration)
        self._pump()
        self._replies = [r for r in self._replies if r.result == wire.REFUSED][-64:]

    def run_trajectory(self, velocity_scaling=1.0, acceleration_scaling=1.0):
        return self._motion(wire.TRAJECTORY, velocity_scaling=velocity_scaling,
                            acceleration_scaling=acceleration_scaling)

    def hold(self):
        return self._motion(wire.HOLD)

    def refusals(self):
        """Replies that refused this client's requests nobody waited for (servo targets)."""
        self._pump()
        out = [Refused(r) for r in self._replies if r.result == wire.REFUSED]
        self._replies = [r for r in self._replies if r.result != wire.REFUSED]
        return out
