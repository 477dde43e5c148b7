"""turret-arc driver kit for Python: the wire contract of docs/driver-contract.md as ctypes mirrors, and the
services opened with exactly the contract's QoS and attributes.

Needs PyPI's ``iceoryx2`` at the version of the Rust crate the controller is built with (pinned in
drivers/python/requirements.txt; the services of two iceoryx2 versions need not be compatible).

    import turret_driver as td
    ports = td.open_driver_ports(prefix, period_ns)      # raises td.ContractError on a foreign service
    ports.publish_state(td.StateSample(seq=k, ...))
    cmd = ports.newest_command()                          # None when nothing arrived
    life = td.hold_life_lock(prefix)                      # the controller sees a crash at once (optional)
    ...
    life.release()                                        # only on an orderly end

A ContractError names the service and the setting; a driver should print it and exit 2, as the Rust
processes do.
"""

import ctypes
import os
import time

import iceoryx2 as iox2

CONTRACT_VERSION = 2
# The timing this kit implements (docs/driver-contract.md): the command answering state k latched at t_(k+1).
TIMING = "next-period"
LAYOUT_VERSION = 1
UNITS = "angles rad, rates rad/s, accelerations rad/s^2, voltages V, t_s s, *_ns ns CLOCK_MONOTONIC"

# StateSample.flags
STATE_FROZEN = 1 << 0
STATE_ROUND_TRIP_VALID = 1 << 1
STATE_SAFE_APPLIED = 1 << 2
STATE_LOCKSTEP = 1 << 3
STATE_DIVERGED = 1 << 4  # the last finite state of a diverged plant: it stops (docs/driver-contract.md)
# CommandSample.flags
COMMAND_END_OF_RUN = 1 << 0
COMMAND_SAFE_COMMAND = 1 << 1

_u64, _u32, _f64 = ctypes.c_uint64, ctypes.c_uint32, ctypes.c_double
_f64x2 = ctypes.c_double * 2


class StateSample(ctypes.Structure):
    """What the driver publishes on ``<prefix>/state`` at every tick (152 bytes)."""

    _fields_ = [
        ("seq", _u64),
        ("step", _u64),
        ("t_sample_ns", _u64),
        ("t_s", _f64),
        ("theta_rad", _f64x2),
        ("theta_dot_rad_s", _f64x2),
        ("theta_bar_rad", _f64x2),
        ("theta_bar_dot_rad_s", _f64x2),
        ("theta_bar_ddot_rad_s2", _f64x2),
        ("applied_u_v", _f64x2),
        ("plant_wake_ns", _u64),
        ("round_trip_ns", _u64),
        ("flags", _u32),
        ("reserved", _u32),
    ]

    @staticmethod
    def type_name():
        return "turret::StateSample.v%d" % LAYOUT_VERSION


class CommandSample(ctypes.Structure):
    """What the controller publishes on ``<prefix>/command`` (64 bytes)."""

    _fields_ = [
        ("answers_seq", _u64),
        ("t_state_ns", _u64),
        ("t_publish_ns", _u64),
        ("cycle", _u64),
        ("u_v", _f64x2),
        ("alpha_hat", _f64),
        ("flags", _u32),
        ("law_flags", _u32),
    ]

    @staticmethod
    def type_name():
        return "turret::CommandSample.v%d" % LAYOUT_VERSION


# The QoS of every turret service (ipc_types::QOS). Exactly these: a service created with others is refused.
QOS = {
    "max_publishers": 1,
    "max_subscribers": 2,
    "max_nodes": 4,
    "subscriber_max_buffer_size": 2,
    "subscriber_max_borrowed_samples": 2,
    "history_size": 0,
    "safe_overflow": True,
}
SUBSCRIBER_BUFFER = 2


def attributes(type_name, period_ns, timing=TIMING):
    """The service attributes of the contract (ipc_types::attributes)."""
    return [
        ("turret.contract_version", str(CONTRACT_VERSION)),
        ("turret.payload", type_name),
        ("turret.period_ns", str(int(period_ns))),
        ("turret.timing", timing),
        ("turret.units", UNITS),
    ]


def state_service_name(prefix):
    return prefix + "/state"


def command_service_name(prefix):
    return prefix + "/command"


class ContractError(Exception):
    """A service that is not the contract's (QoS, payload type or attributes differ): refuse, exit 2."""

    def __init__(self, service, setting, expected, found):
        self.service, self.setting, self.expected, self.found = service, setting, expected, found
        super().__init__(
            "refusing service `%s`: its %s is %s, the turret contract needs %s (it was created by a process "
            "that does not follow docs/driver-contract.md; stop it, or use another service prefix)"
            % (service, setting, found, expected)
        )


def _verify(service_name, service, ctype, period_ns):
    sc = service.static_config
    found = {
        "max_publishers": sc.max_publishers,
        "max_subscribers": sc.max_subscribers,
        "max_nodes": sc.max_nodes,
        "subscriber_max_buffer_size": sc.subscriber_max_buffer_size,
        "subscriber_max_borrowed_samples": sc.subscriber_max_borrowed_samples,
        "history_size": sc.history_size,
        "safe_overflow": sc.has_safe_overflow,
    }
    for key, want in QOS.items():
        if found[key] != want:
            raise ContractError(service_name, "QoS " + key, str(want).lower(), str(found[key]).lower())
    payload = sc.message_type_details.payload
    name = payload.type_name.to_string() if hasattr(payload.type_name, "to_string") else str(payload.type_name)
    have = {}
    for attr in service.attributes.values:
        have.setdefault(attr.key.to_string(), []).append(attr.value.to_string())
    for key, want in attributes(ctype.type_name(), period_ns):
        got = have.get(key, [])
        if got != [want]:
            raise ContractError(
                service_name, "attribute `%s`" % key, "`%s`" % want, "missing" if not got else "`%s`" % "`, `".join(got)
            )
    return name


def _open(node, name, ctype, period_ns):
    verifier = iox2.AttributeVerifier.new()
    for key, value in attributes(ctype.type_name(), period_ns):
        verifier = verifier.require(iox2.AttributeKey.new(key), iox2.AttributeValue.new(value))
    builder = (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(ctype)
        .max_publishers(QOS["max_publishers"])
        .max_subscribers(QOS["max_subscribers"])
        .max_nodes(QOS["max_nodes"])
        .subscriber_max_buffer_size(QOS["subscriber_max_buffer_size"])
        .subscriber_max_borrowed_samples(QOS["subscriber_max_borrowed_samples"])
        .history_size(QOS["history_size"])
        .enable_safe_overflow(QOS["safe_overflow"])
    )
    try:
        service = builder.open_or_create_with_attributes(verifier)
    except Exception as e:
        # iceoryx2 names only the kind of mismatch; open the service as it is to name the setting.
        try:
            existing = node.service_builder(iox2.ServiceName.new(name)).publish_subscribe(ctype).open()
        except Exception as e2:
            raise ContractError(
                name,
                "payload type",
                "%s (size %d, alignment %d)" % (ctype.type_name(), ctypes.sizeof(ctype), ctypes.alignment(ctype)),
                "another type (iceoryx2: %s)" % (e2.args[0] if e2.args else type(e2).__name__),
            ) from None
        _verify(name, existing, ctype, period_ns)
        raise ContractError(name, "static configuration", "the contract's", "refused by iceoryx2: %s" % (e.args[0] if e.args else e)) from None
    # iceoryx2 opens a service whose limits are at least those requested (2 publishers satisfy 1): the
    # contract needs them equal.
    _verify(name, service, ctype, period_ns)
    return service


def create_node(name, root_dir=""):
    """An iceoryx2 node that leaves SIGINT/SIGTERM to Python; ``root_dir`` is rt.ipc_root_dir."""
    iox2.set_log_level(iox2.LogLevel.Fatal)
    builder = iox2.NodeBuilder.new().name(iox2.NodeName.new(name)).signal_handling_mode(iox2.SignalHandlingMode.Disabled)
    if root_dir:
        cfg = iox2.config.global_config()
        g = cfg.global_cfg
        g.root_path = iox2.Path.new(root_dir if root_dir.endswith("/") else root_dir + "/")
        cfg.global_cfg = g
        builder = builder.config(cfg)
    return builder.create(iox2.ServiceType.Ipc)


class DriverPorts:
    """A driver's two ports: the one publisher of ``<prefix>/state``, a subscriber of ``<prefix>/command``."""

    def __init__(self, prefix, period_ns, root_dir="", node_name="python_driver"):
        self.state_name = state_service_name(prefix)
        self.command_name = command_service_name(prefix)
        self.node = create_node(node_name, root_dir)
        self.node.try_cleanup_dead_nodes()
        self.state_service = _open(self.node, self.state_name, StateSample, period_ns)
        try:
            self.publisher = self.state_service.publisher_builder().max_loaned_samples(1).create()
        except Exception as e:
            raise RuntimeError(
                "service `%s` already has its one publisher: another driver or plant-emu is running with the same "
                "service prefix (%s)" % (self.state_name, e)
            ) from None
        self.command_service = _open(self.node, self.command_name, CommandSample, period_ns)
        self.subscriber = self.command_service.subscriber_builder().buffer_size(SUBSCRIBER_BUFFER).create()

    def publish_state(self, state):
        self.publisher.send_copy(state)

    def receive_command(self):
        """The next command received (oldest first), copied out of shared memory; None if none is waiting."""
        sample = self.subscriber.receive()
        if sample is None:
            return None
        c = CommandSample()
        ctypes.memmove(ctypes.byref(c), sample.payload_ptr, ctypes.sizeof(c))
        sample.delete()
        return c

    def newest_command(self):
        """Drains the subscriber: the last command received (None if none)."""
        newest = None
        while True:
            c = self.receive_command()
            if c is None:
                return newest
            newest = c

    def close(self):
        for name in ("subscriber", "publisher"):
            port = getattr(self, name, None)
            if port is not None:
                port.delete()
                setattr(self, name, None)


def open_driver_ports(prefix, period_ns, root_dir="", node_name="python_driver"):
    return DriverPorts(prefix, period_ns, root_dir, node_name)


# --- the life lock (docs/driver-contract.md, "The life lock") ----------------------------------------------

_LIFE_MAGIC = b"TURRLIFE"
_LIFE_VERSION = 1
_LIFE_BYTES = 4096
_LIFE_SLOT = {"controller": 16, "plant": 64}
_EBUSY, _EOWNERDEAD = 16, 130


def life_segment_path(prefix, root_dir=""):
    """/dev/shm/turret-life.<readable prefix>.<FNV-1a 64 of root, NUL, prefix>."""
    readable = "".join(c if (c.isascii() and c.isalnum()) or c in "-_" else "_" for c in prefix[:64])
    h = 0xCBF29CE484222325
    for b in root_dir.encode() + b"\0" + prefix.encode():
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return "/dev/shm/turret-life.%s.%016x" % (readable, h)


def _create_life_segment(path):
    import mmap

    tmp = "%s.tmp-%d-py" % (path, os.getpid())
    fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.ftruncate(fd, _LIFE_BYTES)
        m = mmap.mmap(fd, _LIFE_BYTES)
        buf = (ctypes.c_char * _LIFE_BYTES).from_buffer(m)
        base = ctypes.addressof(buf)
        ctypes.memmove(base, _LIFE_MAGIC, 8)
        ctypes.c_uint32.from_address(base + 8).value = _LIFE_VERSION
        ctypes.c_uint32.from_address(base + 12).value = 40
        attr = ctypes.create_string_buffer(8)
        _libc.pthread_mutexattr_init(attr)
        _libc.pthread_mutexattr_setpshared(attr, 1)  # PTHREAD_PROCESS_SHARED
        _libc.pthread_mutexattr_setrobust(attr, 1)  # PTHREAD_MUTEX_ROBUST
        for off in _LIFE_SLOT.values():
            if _libc.pthread_mutex_init(ctypes.c_void_p(base + off), attr) != 0:
                raise OSError("pthread_mutex_init failed for the life segment %s" % path)
        _libc.pthread_mutexattr_destroy(attr)
        del buf
        m.close()
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass
    finally:
        os.close(fd)
        os.unlink(tmp)


class LifeLock:
    """This process's role held in the life segment: the controller sees our death at its start (the kernel
    releases a dead thread's robust mutexes first thing). Hold it on the thread that runs the loop."""

    def __init__(self, path, role="plant"):
        import mmap

        self.path, self.role = path, role
        deadline = time.monotonic() + 0.2
        while True:
            try:
                fd = os.open(path, os.O_RDWR)
            except FileNotFoundError:
                _create_life_segment(path)
                continue
            st = os.fstat(fd)
            if st.st_size != _LIFE_BYTES or st.st_uid != os.geteuid():
                os.close(fd)
                raise OSError("%s is not a life segment of this user (size %d, uid %d)" % (path, st.st_size, st.st_uid))
            self._map = mmap.mmap(fd, _LIFE_BYTES)
            os.close(fd)
            self._buf = (ctypes.c_char * _LIFE_BYTES).from_buffer(self._map)
            base = ctypes.addressof(self._buf)
            if (ctypes.string_at(base, 8) != _LIFE_MAGIC or ctypes.c_uint32.from_address(base + 8).value != _LIFE_VERSION
                    or ctypes.c_uint32.from_address(base + 12).value != 40):
                raise OSError("%s is not a turret-arc life segment of this version" % path)
            self._mutex = ctypes.c_void_p(base + _LIFE_SLOT[role])
            self._pid = ctypes.c_int32.from_address(base + _LIFE_SLOT[role] + 40)
            r = _libc.pthread_mutex_trylock(self._mutex)
            if r == _EOWNERDEAD:
                _libc.pthread_mutex_consistent(self._mutex)
            elif r == _EBUSY and time.monotonic() < deadline:
                self._drop_map()
                time.sleep(0.001)
                continue
            elif r != 0:
                self._drop_map()
                raise OSError("the %s role of %s is held by another live process (trylock: %d)" % (role, path, r))
            if not os.path.exists(path) or os.stat(path).st_ino != st.st_ino:
                # Removed by the other side's orderly end meanwhile: lock the file there is now.
                _libc.pthread_mutex_unlock(self._mutex)
                self._drop_map()
                continue
            self._pid.value = os.getpid()
            return

    def _drop_map(self):
        self._mutex = self._pid = None
        del self._buf
        self._map.close()

    def release(self):
        """The orderly end. Never call it on an error exit: the lock left held tells the controller."""
        if self._mutex is None:
            return
        self._pid.value = 0
        # The last one out removes the file: both slots ours means nobody else uses it.
        other = "controller" if self.role == "plant" else "plant"
        other_mutex = ctypes.c_void_p(ctypes.addressof(self._buf) + _LIFE_SLOT[other])
        r = _libc.pthread_mutex_trylock(other_mutex)
        if r == _EOWNERDEAD:
            _libc.pthread_mutex_consistent(other_mutex)
        if r in (0, _EOWNERDEAD):
            try:
                os.unlink(self.path)
            except OSError:
                pass
            _libc.pthread_mutex_unlock(other_mutex)
        _libc.pthread_mutex_unlock(self._mutex)
        self._drop_map()


def hold_life_lock(prefix, root_dir="", role="plant"):
    """Holds ``role``'s slot of the prefix's life segment; raises OSError naming the file when it cannot."""
    return LifeLock(life_segment_path(prefix, root_dir), role)


# --- clocks --------------------------------------------------------------------------------------------------

_libc = ctypes.CDLL(None, use_errno=True)
_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def monotonic_ns():
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def sleep_until_ns(t_ns):
    """clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME): wake-up errors do not accumulate."""
    ts = _Timespec(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
    while _libc.clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) == 4:  # EINTR
        pass


class Ticker:
    """Releases on the grid t_k = k T (CLOCK_MONOTONIC), as turret-rt's ticker: a release already past runs at
    once, the ones before it are counted as skipped (never a burst)."""

    def __init__(self, period_ns):
        self.period_ns = period_ns
        self.next_k = monotonic_ns() // period_ns + 1

    def wait(self):
        """Sleeps to the next release; returns (k, release_ns, wake_ns, skipped)."""
        now = monotonic_ns()
        k, skipped = self.next_k, 0
        if k * self.period_ns <= now:
            latest = now // self.period_ns
            if latest > k:
                skipped, k = latest - k, latest
        release = k * self.period_ns
        sleep_until_ns(release)
        self.next_k = k + 1
        return k, release, monotonic_ns(), skipped


def try_realtime(cpu, priority):
    """Best effort, as plant-emu: pin to ``cpu``, SCHED_FIFO ``priority``, mlockall. Returns what failed."""
    failed = []
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as e:
        failed.append("affinity to CPU %d refused (%s)" % (cpu, e.strerror))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as e:
        failed.append("SCHED_FIFO priority %d refused (%s)" % (priority, e.strerror))
    if _libc.mlockall(1 | 2) != 0:  # MCL_CURRENT | MCL_FUTURE
        failed.append("mlockall refused (errno %d)" % ctypes.get_errno())
    return failed
