"""A balloon plant in Python, in place of the Rust `balloon-plant` daemon.

This is a demonstration that `docs/wire.md` alone suffices to take one side of
the loop: it imports nothing of this repository, only the PyPI package
`iceoryx2` (0.10.x, the crate's version; it needs `flatbuffers==25.12.19`) and
the standard library. It reads the scene as `balloon scene` resolves it, so it
re-implements no defaults and no `--set` parsing:

    target/release/balloon scene --scene config/fig4-ilc-g5.toml > /tmp/scene.toml
    python3 examples/python_plant.py --scene /tmp/scene.toml --instance py --out out/py &
    target/release/balloon-controller --scene /tmp/scene.toml --instance py

(The plant first: a controller that hears nothing for `safety.sample_timeout`
publishes the safe voltage and freezes its learning for a period.)

The balloon model is paper Eq. (11) as `src/model/` writes it (Gent or
neo-Hookean membrane; no passive layer, a massless one, or one with inertia,
chosen as `src/scene/assemble.rs` chooses), integrated with classical RK4 in
plain `math` floats (faster per tick than NumPy for a two-element state).
Every expression keeps the Rust operation order, so the two plants agree to
round-off: what remains is glibc's `cbrt` (1 ulp off where Rust's is
correctly rounded) and the Rust plant's trip through volts and back at its
driver boundary, which the wire does not have.

The loop is the Rust plant's lockstep (`plant/src/lockstep.rs`): publish
sample n, wake the controller, wait for the command answering n, integrate the
tick holding its voltage (zero-order hold). Two differences: a controller
silent for `ipc.timeout` ends the run here (the Rust plant holds the last
command, then applies the safe voltage), and commands already waiting when a
sample goes out are dropped (they cannot answer it). It writes `trace.csv` and
`summary.json` into `--out`; the summary's `steady_max_error_pct` is defined as
`src/control/metrics.rs` defines it, so it compares with the Rust summary's.

What it does not support it refuses with a one-line error and exit code 2:
`run.mode = realtime`, any integrator but `rk4`, any `plant.driver` but
`sim`. Other exit codes as the Rust daemons: 3 the state left the model's
domain, 4 an output could not be written, 5 the link failed (no controller,
or no answer within `ipc.timeout`).
"""

import argparse
import ctypes
import importlib.metadata
import json
import math
import os
import signal
import sys
import time
import tomllib

import iceoryx2 as iox2

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_OUTPUT = 4
EXIT_LOOP = 5


class Failure(Exception):
    """A run that cannot go on: the message is printed as one line, the code is the exit code."""

    def __init__(self, message, code):
        super().__init__(message)
        self.code = code


# --------------------------------------------------------------------------
# The wire (docs/wire.md, "Messages"). The field order, the types and the
# type names are the whole contract: iceoryx2 compares the type name, size and
# alignment when a port opens a service another process created.
# --------------------------------------------------------------------------

WIRE_VERSION = 4  # Sample.version
SAMPLE_END = 1  # Sample.flags bit 0: the run is over, answer nothing
SAMPLE_OUTAGE = 2  # bit 1: the plant applies the safe voltage, do not learn
APPLIED_NONE = 2**64 - 1  # applied_seq: the previous tick's voltage answered no sample


class Sample(ctypes.Structure):
    """Plant -> controller, 64 bytes (wire version 4)."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t", ctypes.c_double),
        ("lambda1", ctypes.c_double),
        ("lambda1_dot", ctypes.c_double),
        ("flags", ctypes.c_uint32),
        ("version", ctypes.c_uint32),
        # The command applied over the previous tick, and its voltage: a learning
        # controller learns from what the balloon received, not from its own answer.
        ("applied_seq", ctypes.c_uint64),
        ("applied_voltage", ctypes.c_double),
        # When lambda1 was measured: t, for this plant reads the model at the tick.
        ("reading_t", ctypes.c_double),
    ]

    @staticmethod
    def type_name():
        return "balloon::Sample"


PLAN_TICKS = 128  # VoltageCommand.plan: the voltages planned for the ticks after


class VoltageCommand(ctypes.Structure):
    """Controller -> plant, 1088 bytes (wire version 4). This lockstep plant applies
    the command's own voltage; a realtime plant applies `plan` when answers are late."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("t", ctypes.c_double),
        ("voltage", ctypes.c_double),
        ("lambda_d", ctypes.c_double),
        ("error", ctypes.c_double),
        ("phi_pd", ctypes.c_double),
        ("phi_ilc", ctypes.c_double),
        ("flags", ctypes.c_uint32),
        ("plan_len", ctypes.c_uint32),
        ("plan", ctypes.c_double * PLAN_TICKS),
    ]

    @staticmethod
    def type_name():
        return "balloon::VoltageCommand"


assert ctypes.sizeof(Sample) == 64 and ctypes.sizeof(VoltageCommand) == 64 + 8 * PLAN_TICKS


# --------------------------------------------------------------------------
# The scene, as `balloon scene` prints it. Absent optional keys mean their
# documented defaults (config/README.md).
# --------------------------------------------------------------------------


def load_scene(path):
    try:
        with open(path, "rb") as f:
            scene = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise Failure(f"cannot read the scene {path}: {e}", EXIT_BAD_INPUT) from e
    refuse_unsupported(scene)
    return scene


def refuse_unsupported(scene):
    """Refuse, before anything is opened or written, what this plant does not implement."""
    mode = scene["run"]["mode"]
    if mode != "lockstep":
        raise Failure(f"run.mode = {mode} is not supported by the Python plant (lockstep only)", EXIT_BAD_INPUT)
    integrator = scene["run"]["integrator"]
    if integrator != "rk4":
        raise Failure(f"run.integrator = {integrator} is not supported by the Python plant (rk4 only)", EXIT_BAD_INPUT)
    driver = scene.get("plant", {}).get("driver", "model")
    if driver not in ("model", "sim"):
        raise Failure(f"plant.driver = {driver} is not supported by the Python plant (the model only)", EXIT_BAD_INPUT)
    law = scene["material"]["law"]
    if law not in ("gent", "neo-hookean"):
        raise Failure(f"material.law = {law} is not supported by the Python plant", EXIT_BAD_INPUT)


def period(scene):
    """The excitation period 2π/Ω: the unit of the error metrics."""
    return 2.0 * math.pi / scene["load"]["omega"]


def tick_count(scene):
    """N: the run covers ticks 0..=N (src/scene/mod.rs, `Run::ticks`)."""
    run = scene["run"]
    return math.floor(run["duration"] / run["tick"] * (1.0 + 1e-12))


def whole_periods(scene):
    return math.floor(scene["run"]["duration"] / period(scene) * (1.0 + 1e-12))


def steady_periods(scene):
    default = [15, 20] if scene["control"]["kind"] == "ilc-pd" else [10, 20]
    return scene.get("metrics", {}).get("steady_periods", default)


def units(scene):
    """(seconds per unit of time, volts per unit of voltage), as the Rust summary reports them."""
    u = scene["units"]
    h1 = u.get("h1", u["r1"] / scene["geometry"]["r1_over_h1"])
    t0 = u["r1"] * math.sqrt(u["density"] / u["shear_modulus"])
    phi0 = h1 * math.sqrt(u["shear_modulus"] / u["permittivity"])
    return t0, phi0


# --------------------------------------------------------------------------
# The model (src/model/law.rs, layer.rs, mod.rs). Each piece is a closure over
# its constants, built once, so the tick loop runs only the arithmetic the
# scene needs -- the Python counterpart of the Rust monomorphisation. The
# expressions keep Rust's operation order: floating-point arithmetic is not
# associative, and the same order gives the same bits (the cube root aside,
# see the module's docstring).
# --------------------------------------------------------------------------


def invariant(l):
    """First invariant of the equibiaxial stretch, 2λ² + λ⁻⁴ − 3."""
    inv2 = 1.0 / (l * l)
    return 2.0 * l * l + inv2 * inv2 - 3.0


def gent_limit_stretch(jlim):
    """The stretch λ > 1 where the invariant reaches Jlim (bisection; it grows monotonically)."""
    lo = 1.0
    hi = math.sqrt(0.5 * (jlim + 3.0)) + 1.0
    while invariant(hi) < jlim:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid == lo or mid == hi:
            break
        if invariant(mid) < jlim:
            lo = mid
        else:
            hi = mid
    return lo


def membrane_law(scene):
    """(stress, stretch limit): dW/dλ/μ1 of the membrane law and where it locks up."""
    material = scene["material"]
    if material["law"] == "neo-hookean":

        def neo_hookean(l):
            inv = 1.0 / l
            inv2 = inv * inv
            return 2.0 * (l - inv2 * inv2 * inv)

        return neo_hookean, math.inf

    inv_jlim = 1.0 / material["jlim"]

    def gent(l):
        inv = 1.0 / l
        inv2 = inv * inv
        inv4 = inv2 * inv2
        den = 1.0 - (2.0 * l * l + inv4 - 3.0) * inv_jlim
        # Past the lock-up the law has no meaning: NaN stops the run below.
        return 2.0 * (l - inv4 * inv) / den if den > 0.0 else math.nan

    return gent, gent_limit_stretch(material["jlim"])


def passive_layer(scene):
    """(layer force, accel): the layer's static force, and λ1'' from the membrane's force g."""
    p = scene["passive"]
    a = scene["geometry"]["r1_over_h1"]
    if not p["enabled"] or p["g"] == 1.0:
        return (lambda l: 0.0), (lambda l, ldot, g: -g)

    g_ratio = p["g"]
    g3_minus_1 = g_ratio * g_ratio * g_ratio - 1.0
    m_a = p["m"] * a

    def k_of(l):
        # k = r1/r2 = λ1/(G·λ2) from k³ = λ1³/(λ1³ + G³ − 1): one cube root, no λ2.
        l3 = l * l * l
        return math.cbrt(l3 / (l3 + g3_minus_1))

    def force_with_k(l, k):
        gk = g_ratio * k
        inv1 = 1.0 / l
        inv2 = gk * inv1  # 1/λ2
        return 0.5 * m_a * l * (gk - 1.0) * (4.0 + (inv1 + inv2) * (inv1 * inv1 + inv2 * inv2))

    def force(l):
        return force_with_k(l, k_of(l))

    if p["density_ratio"] == 0.0:
        # A massless layer adds stiffness only.
        return force, (lambda l, ldot, g: -(g + force(l)))

    rho_a = p["density_ratio"] * a

    def inertial(l, ldot, g):
        # m·λ'' + ½m'·λ'² + g = 0 with the layer's added mass m − 1 = ρa·λ1³(1 − k).
        k = k_of(l)
        f = force_with_k(l, k)
        k2 = k * k
        ra_l2 = rho_a * l * l
        mass = 1.0 + ra_l2 * l * (1.0 - k)
        quad = ra_l2 * (0.5 * k2 * k2 - 2.0 * k + 1.5)
        return -(quad * ldot * ldot + g + f) / mass

    return force, inertial


class Balloon:
    """Paper Eq. (11): accel(λ1, λ1', Φ) and the static balance g(λ1, Φ)."""

    def __init__(self, scene):
        stress, self.stretch_limit = membrane_law(scene)
        layer_force, layer_accel = passive_layer(scene)
        pressure = scene["load"]["pressure"]

        def membrane_force(l, phi):
            l2 = l * l
            return stress(l) - l2 * (pressure + 2.0 * phi * phi * l)

        self.accel = lambda l, ldot, phi: layer_accel(l, ldot, membrane_force(l, phi))
        self.static_force = lambda l, phi: membrane_force(l, phi) + layer_force(l)

    def outside_domain(self, l, ldot):
        """Why (λ1, λ1') is no state of the model, or None (src/sim/mod.rs, `check_domain`)."""
        if not (math.isfinite(l) and math.isfinite(ldot)):
            return "the state became non-finite (a step overshot the Gent limit or the loop is unstable)"
        if l >= self.stretch_limit:
            return f"λ1 reached the Gent limit λ = {self.stretch_limit:.6f}"
        if l <= 0.0:
            return "λ1 fell to zero"
        return None


# --------------------------------------------------------------------------
# The starting state: rest at λ_eq, the smallest stable root of g(λ1) = 0
# under the DC voltage (src/model/equilibrium.rs: the same grid and bisection,
# so the same root, but for the round-off of g near it).
# --------------------------------------------------------------------------

UNBOUNDED_SEARCH_LIMIT = 100.0


def scan_grid(limit):
    log_points, linear_points = 400, 20_000
    span = limit - 1.0
    grid = [1.0 + 1e-12 * (1e10 ** (i / log_points)) * span for i in range(log_points)]
    grid += [1.0 + span * (0.01 + 0.98 * i / linear_points) for i in range(linear_points + 1)]
    grid += [limit - 1e-12 * (1e10 ** (i / log_points)) * span for i in reversed(range(log_points))]
    return grid


def bisect(g, a, b, ga):
    while True:
        mid = 0.5 * (a + b)
        if mid <= a or mid >= b:
            return a if abs(ga) < abs(g(b)) else b
        gm = g(mid)
        if gm == 0.0:
            return mid
        if ga * gm < 0.0:
            b = mid
        else:
            a, ga = mid, gm


def extremum(g, a, b, maximum):
    """Golden-section search for the maximum (or minimum) of g on [a, b]."""
    sign = 1.0 if maximum else -1.0
    ratio = 0.5 * (math.sqrt(5.0) - 1.0)
    for _ in range(200):
        if b - a <= 1e-15 * abs(b):
            break
        x1 = b - ratio * (b - a)
        x2 = a + ratio * (b - a)
        if sign * g(x1) > sign * g(x2):
            b = x2
        else:
            a = x1
    x = 0.5 * (a + b)
    return x, g(x)


def lambda_eq(model, phi):
    """The smallest stable equilibrium, or None."""
    limit = min(model.stretch_limit, UNBOUNDED_SEARCH_LIMIT)
    g = lambda l: model.static_force(l, phi)  # noqa: E731
    grid = [(l, g(l)) for l in scan_grid(limit)]
    roots = [1.0] if g(1.0) == 0.0 else []
    for i in range(len(grid) - 1):
        (a, ga), (b, gb) = grid[i], grid[i + 1]
        if not (math.isfinite(ga) and math.isfinite(gb)):
            continue
        if ga * gb < 0.0:
            roots.append(bisect(g, a, b, ga))
        elif i + 2 < len(grid):
            # Two roots close to a fold may both fall between grid points.
            c, gc = grid[i + 2]
            if math.isfinite(gc) and ga * gc > 0.0 and (gb - ga) * (gc - gb) < 0.0:
                x, gx = extremum(g, a, c, gb > ga)
                if gx * ga < 0.0:
                    roots.append(bisect(g, a, x, ga))
                    roots.append(bisect(g, x, c, gx))
    for l in sorted(set(roots)):
        # Stable where dg/dλ1 > 0 (a minimum of the potential).
        h = 1e-6 * l
        hi = min(l + h, 0.5 * (l + limit))
        lo = l - h
        if (g(hi) - g(lo)) / (hi - lo) > 0.0:
            return l
    return None


# --------------------------------------------------------------------------
# Integration: classical RK4 over one tick in `substeps` equal steps, the
# voltage held (src/integrate/rk4.rs). The state is two floats, not a vector.
# --------------------------------------------------------------------------


def rk4_tick(accel, l, v, phi, h, substeps):
    hs = h / substeps
    half = 0.5 * hs
    sixth = hs / 6.0
    for _ in range(substeps):
        a1 = accel(l, v, phi)
        l2, v2 = l + v * half, v + a1 * half
        a2 = accel(l2, v2, phi)
        l3, v3 = l + v2 * half, v + a2 * half
        a3 = accel(l3, v3, phi)
        l4, v4 = l + v3 * hs, v + a3 * hs
        a4 = accel(l4, v4, phi)
        l, v = l + (v + (v2 + v3) * 2.0 + v4) * sixth, v + (a1 + (a2 + a3) * 2.0 + a4) * sixth
    return l, v


# --------------------------------------------------------------------------
# The error metric (src/control/metrics.rs): max |e| per whole period k,
# period k spanning [(k−1)·P, k·P] -- a sample on a boundary counts in both
# periods it closes and opens -- and the steady value the max over periods
# first..=last.
# --------------------------------------------------------------------------


class PeriodErrors:
    def __init__(self, period_length, periods):
        self.period = period_length
        self.periods = periods
        self.max_error = []

    def record(self, t, e):
        x = t / self.period
        nearest = math.floor(x + 0.5)
        self._bump(math.floor(x), abs(e))
        if abs(x - nearest) < 1e-9 and nearest >= 1:
            self._bump(nearest - 1, abs(e))

    def _bump(self, k, e):
        if k >= self.periods:
            return
        while len(self.max_error) <= k:
            self.max_error.append(0.0)
        self.max_error[k] = max(self.max_error[k], e)

    def steady_max(self, first, last):
        if first == 0 or last < first or last > len(self.max_error):
            return None
        return max(self.max_error[first - 1 : last], default=0.0)


# --------------------------------------------------------------------------
# The link (docs/wire.md, "Transport" and "The exchange").
# --------------------------------------------------------------------------

# How long a hybrid wait polls before it blocks (the Rust daemons' HYBRID_SPIN):
# a lockstep answer from a polling controller takes a few µs.
HYBRID_SPIN_NS = 50_000
# Blocking waits sleep at most this long at a time, so that SIGINT/SIGTERM
# (handled by Python, see `main`) are seen promptly.
BLOCK_SLICE_S = 0.05

# What opening the link may raise, and what a send or a receive may raise once it is up.
SETUP_ERRORS = (
    iox2.NodeCreationFailure,
    iox2.PublishSubscribeOpenOrCreateError,
    iox2.EventOpenOrCreateError,
    iox2.NotifierCreateError,
    iox2.ListenerCreateError,
)
LINK_ERRORS = (iox2.LoanError, iox2.SendError, iox2.NotifierNotifyError, iox2.ReceiveError, iox2.ListenerWaitError)

stop_requested = False


def open_retrying(open_service):
    """The controller opens the same services at about the same time: one of us may
    find a service half created. Retry for a short while, as the Rust daemons do."""
    started = time.monotonic()
    while True:
        try:
            return open_service()
        except (iox2.PublishSubscribeOpenOrCreateError, iox2.EventOpenOrCreateError):
            if time.monotonic() - started > 2.0:
                raise
            time.sleep(0.002)


class Link:
    """The plant's side: publishes Sample, receives VoltageCommand."""

    def __init__(self, node, instance, notify):
        self.notify = notify
        sample, command = f"{instance}/sample", f"{instance}/command"
        self.sample = open_retrying(lambda: self._pubsub(node, sample, Sample))
        self.command = open_retrying(lambda: self._pubsub(node, command, VoltageCommand))
        self.sample_event = open_retrying(lambda: self._event(node, sample))
        self.command_event = open_retrying(lambda: self._event(node, command))
        try:
            self.publisher = self.sample.publisher_builder().create()
            self.subscriber = self.command.subscriber_builder().create()
        except (iox2.PublisherCreateError, iox2.SubscriberCreateError) as e:
            # One publisher and one subscriber per service: a port already held
            # means another plant serves this instance.
            raise Failure(f"refused: another plant holds the ports of {instance} ({e!r})", EXIT_LOOP) from e
        self.notifier = self.sample_event.notifier_builder().create()
        self.listener = self.command_event.listener_builder().create()

    @staticmethod
    def _pubsub(node, name, payload):
        # The exact settings of docs/wire.md: the creator sets them, an opener
        # must ask for compatible ones.
        return (
            node.service_builder(iox2.ServiceName.new(name))
            .publish_subscribe(payload)
            .max_publishers(1)
            .max_subscribers(1)
            .history_size(0)
            .subscriber_max_buffer_size(4)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(True)
            .open_or_create()
        )

    @staticmethod
    def _event(node, name):
        builder = node.service_builder(iox2.ServiceName.new(name)).event()
        return builder.max_notifiers(1).max_listeners(1).open_or_create()

    def peer_connected(self):
        # The controller's listener too: a wake-up sent before it exists is lost.
        # (In the Python API `dynamic_config` and its counts are properties.)
        return (
            self.sample.dynamic_config.number_of_subscribers >= 1
            and self.command.dynamic_config.number_of_publishers >= 1
            and self.sample_event.dynamic_config.number_of_listeners >= 1
        )

    def wait_for_peer(self, timeout):
        """True once the controller is there (history is 0: a sample sent earlier is lost)."""
        deadline = time.monotonic() + timeout
        while not self.peer_connected():
            if stop_requested:
                return False
            if time.monotonic() > deadline:
                raise Failure(f"no peer on the instance's services after {timeout} s", EXIT_LOOP)
            time.sleep(0.001)
        return True

    def send(self, seq, t, lambda1, lambda1_dot, flags, applied):
        """Sample `seq`; `applied` is (seq of the command applied over the tick before, or
        None for the safe voltage; its voltage)."""
        applied_seq, applied_voltage = applied
        seq_field = APPLIED_NONE if applied_seq is None else applied_seq
        payload = Sample(seq, t, lambda1, lambda1_dot, flags, WIRE_VERSION, seq_field, applied_voltage, t)
        sample = self.publisher.loan_uninit()
        sample.write_payload(payload).send()
        if self.notify:
            self.notifier.notify()

    def try_receive(self):
        """The oldest command waiting as a tuple, or None. The chunk is released at once
        (a subscriber may borrow one sample at a time)."""
        sample = self.subscriber.receive()
        if sample is None:
            return None
        c = sample.payload().contents
        command = (c.seq, c.voltage)
        sample.delete()
        return command

    def discard_waiting(self):
        """Drop every command already received; returns how many."""
        count = 0
        while self.try_receive() is not None:
            count += 1
        return count

    def receive(self, deadline_ns, wait):
        """The next command before `deadline_ns` (perf_counter_ns), waiting as `realtime.wait`
        says (lockstep: "paced" waits as "hybrid"); None when the deadline passed or a stop
        was requested."""
        if wait != "block":
            # Poll: the fastest answer, at the price of a core while waiting.
            spin_until = deadline_ns if wait == "spin" else min(deadline_ns, time.perf_counter_ns() + HYBRID_SPIN_NS)
            while time.perf_counter_ns() < spin_until and not stop_requested:
                command = self.try_receive()
                if command is not None:
                    return command
            if wait == "spin":
                return None
        while True:
            command = self.try_receive()
            if command is not None:
                # Drain the wake-ups that announced it: the listener is level-triggered.
                self.listener.try_wait()
                return command
            left = (deadline_ns - time.perf_counter_ns()) / 1e9
            if left <= 0.0 or stop_requested:
                return None
            try:
                # A wake-up may be stale (its command already taken): loop and re-check.
                self.listener.timed_wait(iox2.Duration.from_secs_f64(min(left, BLOCK_SLICE_S)))
            except iox2.ListenerWaitError:
                pass  # a signal interrupted the wait; the flag above says whether to stop

    def close(self):
        """Explicit teardown: without it the interpreter exits without running the Rust
        destructors, and the node stays behind as dead with all its files."""
        for port in (self.listener, self.notifier, self.subscriber, self.publisher):
            port.delete()
        del self.listener, self.notifier, self.subscriber, self.publisher
        del self.sample, self.command, self.sample_event, self.command_event


# --------------------------------------------------------------------------
# The lockstep run.
# --------------------------------------------------------------------------


class Hold:
    """What to apply for a command that cannot be used (as `plant/src/watchdog.rs`): a
    non-finite voltage is refused and the last usable command held, for less than
    `safety.command_timeout` (seconds of the balloon's time, counted in ticks), then the safe voltage; a negative one (or one
    above `control.v_max`) is clamped. Each kind is logged once. While the safe voltage is
    on, the samples carry the OUTAGE flag so that the controller learns nothing from them."""

    def __init__(self, scene):
        self.v_max = scene["control"].get("v_max")
        t0, _ = units(scene)
        tick_seconds = scene["run"]["tick"] * t0
        self.timeout_ticks = max(1, math.ceil(scene["safety"]["command_timeout"] / tick_seconds * (1.0 - 1e-12)))
        self.safe = scene["safety"]["safe_voltage"]
        self.held = None  # (voltage, seq) of the last usable command
        self.silent_ticks = 0
        self.safe_applied = False
        self.refused = 0
        self.clamped = 0

    def apply(self, seq, voltage):
        """(voltage, the seq of the command it came from or None) to apply for the command
        answering sample `seq`."""
        if not math.isfinite(voltage):
            self.refused += 1
            if self.refused == 1:
                log(f"refused command for sample {seq}: command voltage {voltage} is not a finite number")
            self.silent_ticks += 1
            if self.held is not None and self.silent_ticks < self.timeout_ticks:
                return self.held
            self.safe_applied = True
            return (self.safe, None)
        clamped = 0.0 if voltage < 0.0 else voltage
        if self.v_max is not None:
            clamped = min(clamped, self.v_max)
        if clamped != voltage:
            self.clamped += 1
            if self.clamped == 1:
                log(f"command voltage {voltage} out of [0, v_max]: {clamped} applied (logged once)")
        self.silent_ticks = 0
        self.safe_applied = False
        self.held = (clamped, seq)
        return self.held


class Trace:
    """trace.csv: one row per recorded tick, floats as repr() so they read back exactly."""

    def __init__(self, out, decimate, last_tick):
        self.file = open(os.path.join(out, "trace.csv"), "w", buffering=1 << 20)
        self.file.write("t,lambda1,lambda1_dot,voltage,lambda_d,error\n")
        self.decimate, self.last_tick = decimate, last_tick

    def row(self, n, t, l, v, voltage, lambda_d, error):
        if n % self.decimate == 0 or n == self.last_tick:
            self.file.write(f"{t!r},{l!r},{v!r},{voltage!r},{lambda_d!r},{error!r}\n")

    def close(self):
        self.file.close()


def percentiles_us(values_ns):
    if not values_ns:
        return None
    s = sorted(values_ns)
    pick = lambda q: s[min(len(s) - 1, int(q * len(s)))] / 1e3  # noqa: E731
    return {"p50": pick(0.5), "p99": pick(0.99), "p999": pick(0.999), "max": s[-1] / 1e3}


class Stop(Exception):
    """A run that ended early: the message for the summary, and the exit code."""

    def __init__(self, message, code):
        super().__init__(message)
        self.code = code


def exchange(link, n, t, l, v, flags, applied, timeout_s, wait):
    """Publish sample n; the command answering it, (seq, voltage), and how many stale
    commands were dropped on the way."""
    try:
        # Whatever waits before sample n is out cannot answer it: older answers, or the
        # safe voltage a controller publishes, numbered n, when it has heard nothing for
        # safety.sample_timeout. Taken as the answer to n, it would apply the safe
        # voltage for a tick and make n's real answer look stale.
        stale = link.discard_waiting()
        link.send(n, t, l, v, flags, applied)
        deadline_ns = time.perf_counter_ns() + int(timeout_s * 1e9)
        while True:
            command = link.receive(deadline_ns, wait)
            if command is None or command[0] == n:
                break
            stale += 1  # an answer to an older sample (a controller catching up)
    except LINK_ERRORS as e:
        raise Stop(f"stopped at T = {t}: the link failed: {e!r}", EXIT_LOOP) from e
    if command is None:
        if stop_requested:
            raise Stop(f"stopped at T = {t}: interrupted by a signal", EXIT_OK)
        raise Stop(f"stopped at T = {t}: no command for sample {n} within ipc.timeout = {timeout_s} s", EXIT_LOOP)
    return command, stale


def advance(model, l, v, voltage, t, tick, substeps):
    """The state one tick on; Stop if it left the model's domain."""
    nl, nv = rk4_tick(model.accel, l, v, voltage, tick, substeps)
    why = model.outside_domain(nl, nv)
    if why is not None:
        raise Stop(f"diverged between T = {t} and T = {t + tick}: {why}", EXIT_DIVERGED)
    return nl, nv


def run(scene, link, model, x0, eq, out):
    """Ticks 0..=N in lockstep; the figures for the summary. The recorded error is the
    balloon's, λ1d(t) − λ1 with λ1d = λ_eq + A·sin(Ωt) (src/control/pd.rs), whatever
    command was applied."""
    tick, substeps = scene["run"]["tick"], scene["run"]["substeps"]
    last = tick_count(scene)
    wait = scene["realtime"]["wait"]
    timeout = scene["ipc"]["timeout"]
    hold = Hold(scene)
    errors = PeriodErrors(period(scene), whole_periods(scene))
    trace = Trace(out, scene["output"]["decimate"], last)
    round_trips, stale = [], 0
    amplitude, omega = scene["control"]["amplitude"], scene["load"]["omega"]
    l, v = x0
    # Before tick 0 the balloon is at the safe voltage.
    applied = (None, scene["safety"]["safe_voltage"])
    l_min, l_max = math.inf, -math.inf
    n, t, t_recorded = 0, 0.0, 0.0
    stopped = None
    started = time.perf_counter()
    try:
        for n in range(last + 1):
            t = n * tick
            sent = time.perf_counter_ns()
            flags = SAMPLE_OUTAGE if hold.safe_applied else 0
            command, dropped = exchange(link, n, t, l, v, flags, applied, timeout, wait)
            round_trips.append(time.perf_counter_ns() - sent)
            stale += dropped
            voltage, seq = hold.apply(*command)
            applied = (seq, voltage)
            lambda_d = eq + amplitude * math.sin(omega * t) if eq is not None else 0.0
            e = lambda_d - l
            trace.row(n, t, l, v, voltage, lambda_d, e)
            errors.record(t, e)
            l_min, l_max, t_recorded = min(l_min, l), max(l_max, l), t
            if n < last:
                # Zero-order hold: the command's voltage over the whole tick.
                l, v = advance(model, l, v, voltage, t, tick, substeps)
    except Stop as e:
        stopped = e
    finally:
        wall = time.perf_counter() - started
        # The run is over (or stopped): tell the controller, keep what was recorded.
        try:
            link.send(n + 1, t, math.nan, math.nan, SAMPLE_END, applied)
        except LINK_ERRORS as e:
            log(f"could not tell the controller the run ended: {e!r}")
        trace.close()
    first, last_period = steady_periods(scene)
    steady = errors.steady_max(first, last_period) if scene["control"]["kind"] != "none" else None
    amplitude = scene["control"]["amplitude"]
    return {
        "ticks": n,  # ticks integrated: a run stopped at sample n integrated n
        "t_end": t_recorded,
        "lambda1_min": l_min,
        "lambda1_max": l_max,
        "period_max_error": errors.max_error,
        "steady_periods": [first, last_period],
        "steady_max_error": steady,
        "steady_max_error_pct": None if steady is None else 100.0 * steady / amplitude,
        "amplitude": amplitude,
        "diverged": stopped is not None and stopped.code == EXIT_DIVERGED,
        "error": None if stopped is None else str(stopped),
        "exit_code": EXIT_OK if stopped is None else stopped.code,
        "wall_seconds": wall,
        "ticks_per_second": n / wall if wall > 0 else None,
        "round_trip_us": percentiles_us(round_trips),
        "stale_commands": stale,
        "refused_commands": hold.refused,
        "clamped_commands": hold.clamped,
    }


def log(message):
    print(f"python-plant: {message}", file=sys.stderr, flush=True)


def write_summary(out, summary):
    path = os.path.join(out, "summary.json")
    tmp = path + ".tmp"
    try:
        with open(tmp, "w") as f:
            json.dump(summary, f, indent=2, allow_nan=False)
            f.write("\n")
        os.replace(tmp, path)  # atomic: a reader never sees half a summary
    except (OSError, ValueError) as e:
        raise Failure(f"cannot write {path}: {e}", EXIT_OUTPUT) from e


def request_stop(signum, frame):
    global stop_requested
    stop_requested = True


def plant(args):
    scene = load_scene(args.scene)
    model = Balloon(scene)
    v_dc = scene["load"]["v_dc"]
    eq = lambda_eq(model, v_dc)
    l0 = scene["initial"].get("lambda1", eq)
    # A closed loop needs λ_eq even with initial.lambda1 set: its reference oscillates about it.
    if l0 is None or (eq is None and scene["control"]["kind"] != "none"):
        raise Failure(
            f"no stable equilibrium for load.pressure = {scene['load']['pressure']} and load.v_dc = {v_dc}: "
            "the balloon would inflate without bound; lower either, or set initial.lambda1",
            EXIT_BAD_INPUT,
        )
    x0 = (l0, scene["initial"]["lambda1_dot"])

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    # The default configuration (docs/wire.md), given explicitly: no search for a config file.
    # Signals stay with Python (`request_stop`), so iceoryx2 installs no handlers of its own.
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(f"{args.instance.replace('/', '-')}-plant"))
        .config(iox2.config.default())
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )
    # A spinning pair saves the notification system call (docs/wire.md, step 2).
    link = Link(node, args.instance, notify=scene["realtime"]["wait"] != "spin")
    try:
        log(f"ports open on {args.instance}, waiting for the controller")
        if not link.wait_for_peer(scene["ipc"]["timeout"]):
            return EXIT_OK
        try:
            os.makedirs(args.out, exist_ok=True)
        except OSError as e:
            raise Failure(f"cannot write {args.out}: {e}", EXIT_OUTPUT) from e
        figures = run(scene, link, model, x0, eq, args.out)
    finally:
        link.close()
        del link, node
    t0, phi0 = units(scene)
    summary = {
        "plant": "examples/python_plant.py",
        "iceoryx2": importlib.metadata.version("iceoryx2"),
        "lambda_eq": eq,
        "stretch_limit": model.stretch_limit if math.isfinite(model.stretch_limit) else None,
        **figures,
        "time_unit_seconds": t0,
        "voltage_unit_volts": phi0,
        "scene": scene,
    }
    write_summary(args.out, summary)
    if figures["error"] is not None:
        log(figures["error"])
    return figures["exit_code"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", required=True, help="the scene as `balloon scene` prints it")
    parser.add_argument("--instance", default="balloon", help="prefix of every service name")
    parser.add_argument("--out", default="out/python-plant", help="folder for trace.csv and summary.json")
    args = parser.parse_args()
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    try:
        return plant(args)
    except Failure as e:
        print(f"error: {e}", file=sys.stderr)
        return e.code
    except KeyError as e:
        print(f"error: scene key {e} missing (pass the output of `balloon scene`)", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SETUP_ERRORS as e:
        # e.g. a service of this instance opened with other settings or payload types
        print(f"error: iceoryx2: {e!r}", file=sys.stderr)
        return EXIT_LOOP


if __name__ == "__main__":
    sys.exit(main())
