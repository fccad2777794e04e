"""A stand-in for rospy over one in-process master: the ROS 1 transport seam only.

Each rule cites the source it models, ros/ros_comm at ``845f746`` (noetic-devel):
``clients/rospy/src/rospy/`` (``client.py``, ``core.py``, ``topics.py``, ``impl/``) and
``tools/rosmaster/src/rosmaster/registrations.py``. Anything frankapy or visclab does not
call is left out, so a new call fails loudly (AttributeError) instead of passing.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import queue
import signal
import threading
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

DEBUG, INFO, WARN, ERROR, FATAL = 1, 2, 4, 8, 16  # rosgraph_msgs/Log levels
_LOG = logging.getLogger("rospy")


class ROSException(Exception):
    """rospy.exceptions.ROSException."""


class ROSInterruptException(ROSException, KeyboardInterrupt):
    """rospy.exceptions.ROSInterruptException (a KeyboardInterrupt too, exceptions.py)."""


class ServiceException(ROSException):
    """rospy.service.ServiceException: the call could not be made or the server failed."""


# -- time (rostime.py) ------------------------------------------------------------------


class _Duration:
    def __init__(self, secs: float = 0, nsecs: int = 0) -> None:
        total = round(secs * 1e9) + int(nsecs)
        self.secs, self.nsecs = divmod(total, 1_000_000_000)

    @classmethod
    def from_sec(cls, seconds: float) -> Any:
        return cls(0, round(seconds * 1e9))

    def to_sec(self) -> float:
        return self.secs + self.nsecs / 1e9

    def to_nsec(self) -> int:
        return self.secs * 1_000_000_000 + self.nsecs

    def is_zero(self) -> bool:
        return self.to_nsec() == 0

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Duration) and self.to_nsec() == other.to_nsec()

    def __lt__(self, other: Any) -> bool:
        return self.to_nsec() < other.to_nsec()

    def __hash__(self) -> int:
        return hash(self.to_nsec())

    def __repr__(self) -> str:
        return f"{type(self).__name__}[{self.to_nsec()}]"


class Duration(_Duration):
    """rospy.Duration; ``Duration()`` is zero, which waits read as "forever"."""


class Time(_Duration):
    """rospy.Time: wall time (no /use_sim_time here)."""

    @classmethod
    def now(cls) -> Time:
        return cls(0, _time.time_ns())

    def __sub__(self, other: Any) -> Any:
        if isinstance(other, Time):
            return Duration(0, self.to_nsec() - other.to_nsec())
        return Time(0, self.to_nsec() - other.to_nsec())

    def __add__(self, other: Duration) -> Time:
        return Time(0, self.to_nsec() + other.to_nsec())


def get_time() -> float:
    return _time.time()


def get_rostime() -> Time:
    return Time.now()


# -- the master (rosmaster) ---------------------------------------------------------------


@dataclass
class _Node:
    name: str
    on_shutdown: Callable[[str], None]


@dataclass
class _Subscription:
    topic: str
    callback: Callable[[Any], None]
    messages: queue.Queue[Any]
    node: str
    thread: threading.Thread | None = None
    closed: threading.Event = field(default_factory=threading.Event)


class Master:
    """The graph: nodes, publishers, subscribers and services by name.

    A node registered under a name another node holds shuts the older one down
    ("new node registered with same name", rosmaster/registrations.py:455-467).
    """

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self.running = False
        self.nodes: dict[str, _Node] = {}
        self.publishers: dict[str, set[str]] = {}
        self.subscriptions: dict[str, list[_Subscription]] = {}
        self.services: dict[str, tuple[str, Callable[[Any], Any]]] = {}
        self.latched: dict[str, Any] = {}

    def register_node(self, name: str, on_shutdown: Callable[[str], None]) -> None:
        with self.lock:
            old = self.nodes.get(name)
            self.nodes[name] = _Node(name, on_shutdown)
        if old is not None:
            self.drop_node(old.name, keep=self.nodes[name])
            old.on_shutdown("new node registered with same name")

    def drop_node(self, name: str, keep: _Node | None = None) -> None:
        """Forget what node ``name`` registered (it shut down)."""
        with self.lock:
            if keep is None and name in self.nodes:
                del self.nodes[name]
            for nodes in self.publishers.values():
                nodes.discard(name)
            for subs in self.subscriptions.values():
                for sub in [s for s in subs if s.node == name]:
                    sub.closed.set()
                    subs.remove(sub)
            for service in [s for s, (n, _) in self.services.items() if n == name]:
                del self.services[service]

    def advertise(self, topic: str, node: str) -> None:
        with self.lock:
            self.publishers.setdefault(topic, set()).add(node)

    def unadvertise(self, topic: str, node: str) -> None:
        with self.lock:
            self.publishers.get(topic, set()).discard(node)

    def publish(self, topic: str, message: Any, latch: bool = False) -> None:
        with self.lock:
            subs = list(self.subscriptions.get(topic, ()))
            if latch:
                self.latched[topic] = message
        for sub in subs:
            _offer(sub.messages, message)

    def subscribe(self, sub: _Subscription) -> None:
        with self.lock:
            self.subscriptions.setdefault(sub.topic, []).append(sub)
            latched = self.latched.get(sub.topic)
        if latched is not None:
            _offer(sub.messages, latched)

    def unsubscribe(self, sub: _Subscription) -> None:
        with self.lock:
            subs = self.subscriptions.get(sub.topic, [])
            if sub in subs:
                subs.remove(sub)
        sub.closed.set()

    def register_service(self, name: str, node: str, handler: Callable[[Any], Any]) -> None:
        with self.lock:
            self.services[name] = (node, handler)

    def unregister_service(self, name: str) -> None:
        with self.lock:
            self.services.pop(name, None)

    def system_state(self) -> list[list[Any]]:
        """getSystemState's [publishers, subscribers, services], each [name, [nodes]]."""
        if not self.running:
            raise ConnectionRefusedError(111, "Connection refused")
        with self.lock:
            pubs = [[t, sorted(n)] for t, n in self.publishers.items() if n]
            subs = [[t, sorted({s.node for s in v})] for t, v in self.subscriptions.items() if v]
            services = [[s, [n]] for s, (n, _) in self.services.items()]
        return [pubs, subs, services]


def _offer(messages: queue.Queue[Any], message: Any) -> None:
    """A full subscriber queue drops its oldest message (topics.py, queue_size)."""
    while True:
        try:
            messages.put_nowait(message)
            return
        except queue.Full:
            with contextlib.suppress(queue.Empty):
                messages.get_nowait()


MASTER = Master()


def _standin_reset() -> None:
    """Tests: a new master and no client node (as a new roscore and a new process)."""
    global MASTER, _init_args, _node_name
    for node in list(MASTER.nodes.values()):
        MASTER.drop_node(node.name)
    MASTER = Master()
    _init_args = None
    _node_name = None
    _shutdown.clear()
    _shutdown_hooks.clear()


# -- this process's node (client.py, core.py) ---------------------------------------------

_init_args: tuple[Any, ...] | None = None
_node_name: str | None = None
_shutdown = threading.Event()
_shutdown_hooks: list[Callable[..., None]] = []
_signal_chain: dict[int, Any] = {}


def init_node(
    name: str,
    argv: Any = None,
    anonymous: bool = False,
    log_level: int | None = None,
    disable_rostime: bool = False,
    disable_rosout: bool = False,
    disable_signals: bool = False,
    xmlrpc_port: int = 0,
    tcpros_port: int = 0,
) -> None:
    """Register this process's one node (client.py:190-300)."""
    global _init_args, _node_name
    args = (name, argv, anonymous, log_level, disable_rostime, disable_signals)
    if _init_args is not None:  # client.py:272-276
        if _init_args != args:
            raise ROSException(
                "rospy.init_node() has already been called with different arguments: "
                + str(_init_args)
            )
        return
    if not MASTER.running:  # rospy blocks until the master answers; tests see it at once
        raise ROSException(f"Unable to register with master node: {name}")
    _init_args = args
    if not disable_signals:  # core.py:621-624 (must run on the main thread)
        _signal_chain[signal.SIGTERM] = signal.signal(signal.SIGTERM, _ros_signal)
        _signal_chain[signal.SIGINT] = signal.signal(signal.SIGINT, _ros_signal)
    if anonymous:  # client.py:297-300
        name = f"{name}_{os.getpid()}_{int(_time.time() * 1000)}"
    _node_name = "/" + name.lstrip("/")
    MASTER.register_node(_node_name, signal_shutdown)


def _ros_signal(sig: int, frame: Any) -> None:
    """core.py:606-613: shut the node down, then chain to the previous handler."""
    signal_shutdown(f"signal-{sig}")
    previous = _signal_chain.get(sig)
    if callable(previous):
        with contextlib.suppress(KeyboardInterrupt):
            previous(sig, frame)


def signal_shutdown(reason: str) -> None:
    """core.py signal_shutdown: run the hooks once and drop the node's registrations."""
    if _shutdown.is_set():
        return
    _shutdown.set()
    _LOG.info("shutdown request: %s", reason)
    for hook in list(_shutdown_hooks):
        try:
            hook(reason)
        except TypeError:
            hook()
    if _node_name is not None:
        MASTER.drop_node(_node_name)


def is_shutdown() -> bool:
    return _shutdown.is_set()


def on_shutdown(hook: Callable[..., None]) -> None:
    _shutdown_hooks.append(hook)


def get_name() -> str:
    return _node_name or "/unnamed"


def _require_node() -> str:
    if _node_name is None:  # rospy raises once a Publisher etc. needs a node (topics.py)
        raise ROSException("rospy.init_node() has not been called")
    return _node_name


def sleep(duration: float | Duration) -> None:
    seconds = duration.to_sec() if isinstance(duration, _Duration) else float(duration)
    if _shutdown.wait(max(seconds, 0.0)):
        raise ROSInterruptException("ROS shutdown request")


class Rate:
    def __init__(self, hz: float) -> None:
        self._period_s = 1.0 / hz
        self._last = _time.monotonic()

    def sleep(self) -> None:
        self._last += self._period_s
        delay = self._last - _time.monotonic()
        if delay < 0:
            self._last = _time.monotonic()
        sleep(max(delay, 0.0))


def loginfo(msg: str, *args: Any) -> None:
    _LOG.info(msg, *args)


def logwarn(msg: str, *args: Any) -> None:
    _LOG.warning(msg, *args)


def logerr(msg: str, *args: Any) -> None:
    _LOG.error(msg, *args)


logdebug = loginfo


# -- topics (topics.py) -------------------------------------------------------------------


class Publisher:
    def __init__(
        self, name: str, data_class: type, queue_size: int | None = None, latch: bool = False
    ) -> None:
        self.name = _resolve(name)
        self.data_class = data_class
        self._latch = latch
        self._node = _require_node()
        MASTER.advertise(self.name, self._node)

    def publish(self, *args: Any, **kwargs: Any) -> None:
        if is_shutdown():  # topics.py Publisher.publish after shutdown
            raise ROSException("publish() to a closed topic")
        message = (
            args[0]
            if len(args) == 1 and isinstance(args[0], self.data_class)
            else (self.data_class(*args, **kwargs))
        )
        MASTER.publish(self.name, message, self._latch)

    def unregister(self) -> None:
        MASTER.unadvertise(self.name, self._node)


class Subscriber:
    """Callbacks run on the subscription's own thread, as rospy's do (one per topic)."""

    def __init__(
        self,
        name: str,
        data_class: type,
        callback: Callable[..., None] | None = None,
        callback_args: Any = None,
        queue_size: int | None = None,
        buff_size: int = 65536,
        tcp_nodelay: bool = False,
    ) -> None:
        self.name = _resolve(name)
        node = _require_node()
        limit = queue_size if queue_size else 0

        def deliver(message: Any) -> None:
            if callback is None:
                return
            if callback_args is None:
                callback(message)
            else:
                callback(message, callback_args)

        self._sub = _Subscription(self.name, deliver, queue.Queue(limit), node)
        self._sub.thread = threading.Thread(target=self._run, daemon=True, name=f"sub{name}")
        self._sub.thread.start()
        MASTER.subscribe(self._sub)

    def _run(self) -> None:
        sub = self._sub
        while not sub.closed.is_set() and not _shutdown.is_set():
            try:
                message = sub.messages.get(timeout=0.05)
            except queue.Empty:
                continue
            sub.callback(message)

    def unregister(self) -> None:
        MASTER.unsubscribe(self._sub)

    def get_num_connections(self) -> int:
        return len(MASTER.publishers.get(self.name, ()))


def wait_for_message(topic: str, topic_type: type, timeout: float | None = None) -> Any:
    """client.py:391-420."""
    received: list[Any] = []
    got = threading.Event()

    def keep(message: Any) -> None:
        if not received:
            received.append(message)
            got.set()

    sub = Subscriber(topic, topic_type, keep)
    try:
        deadline = None if timeout is None else _time.monotonic() + timeout
        while not got.wait(0.01):
            if is_shutdown():
                raise ROSInterruptException("rospy shutdown")
            if deadline is not None and _time.monotonic() > deadline:
                raise ROSException(f"timeout exceeded while waiting for message on topic {topic}")
        return received[0]
    finally:
        sub.unregister()


# -- services (impl/tcpros_service.py) ----------------------------------------------------


def wait_for_service(service: str, timeout: float | None = None) -> None:
    """Poll the master until ``service`` is registered (tcpros_service.py wait_for_service)."""
    name = _resolve(service)
    deadline = None if timeout is None else _time.monotonic() + timeout
    while True:
        with MASTER.lock:
            if MASTER.running and name in MASTER.services:
                return
        if is_shutdown():
            raise ROSInterruptException("rospy shutdown")
        if deadline is not None and _time.monotonic() > deadline:
            raise ROSException(f"timeout exceeded while waiting for service {name}")
        _time.sleep(0.01)


class ServiceProxy:
    def __init__(self, name: str, service_class: type, persistent: bool = False) -> None:
        self.resolved_name = _resolve(name)
        self.request_class = service_class._request_class
        self.response_class = service_class._response_class

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.call(*args, **kwargs)

    def call(self, *args: Any, **kwargs: Any) -> Any:
        if len(args) == 1 and isinstance(args[0], self.request_class):
            request = args[0]
        else:
            request = self.request_class(*args, **kwargs)
        with MASTER.lock:
            entry = MASTER.services.get(self.resolved_name)
        if entry is None:
            raise ServiceException(f"service [{self.resolved_name}] unavailable")
        try:
            return entry[1](request)
        except Exception as error:  # the server's exception reaches the caller as this
            raise ServiceException(f"service [{self.resolved_name}] failed: {error}") from error


class Service:
    """A server in this process's node."""

    def __init__(self, name: str, service_class: type, handler: Callable[[Any], Any]) -> None:
        self.resolved_name = _resolve(name)
        MASTER.register_service(self.resolved_name, _require_node(), handler)

    def shutdown(self, reason: str = "") -> None:
        MASTER.unregister_service(self.resolved_name)


def _resolve(name: str) -> str:
    if name.startswith("/"):
        return name
    return "/" + name


_ids = itertools.count(1)
