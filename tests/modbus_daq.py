"""A DAQ box with a balloon behind it, on Modbus TCP, for tests/modbus.rs.

A pymodbus server (the maintained Python Modbus library, pinned in
tests/python-requirements.txt) laid out as the scene's `[plant.modbus]` says:
the stretch sensor at `sensor.register` (λ1 mapped back through
`sensor.scale` and `sensor.offset`) and the amplifier's DAC at
`amplifier.register`. Behind it the balloon of the scene, integrated in real
time with the model of examples/python_plant.py (the same equations and
RK4 as the Rust model): on every request the balloon is advanced from the
last request to now under the voltage the DAC held, in steps of at most
`run.tick / run.substeps`.

    python tests/modbus_daq.py --scene SCENE.toml --port PORT --ready FILE
        [--slow-every N --slow-seconds S]

`SCENE.toml` is the scene as `balloon scene` resolves it (every key spelled
out). The server writes FILE once it listens. With --slow-every N every N-th
reading is answered S seconds late (a slow or busy box). It stops on
SIGTERM or SIGINT.
"""

import argparse
import asyncio
import gc
import importlib.util
import math
import os
import signal
import struct
import sys
import time
import tomllib

from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

HERE = os.path.dirname(os.path.abspath(__file__))
spec = importlib.util.spec_from_file_location("python_plant", os.path.join(HERE, "..", "examples", "python_plant.py"))
plant = importlib.util.module_from_spec(spec)
spec.loader.exec_module(plant)


def words(fmt, value):
    """`value` as the registers of `fmt` (the driver's RegisterFormat)."""
    if fmt == "f32":
        return list(struct.unpack(">HH", struct.pack(">f", value)))
    if fmt == "f32-swapped":
        hi, lo = struct.unpack(">HH", struct.pack(">f", value))
        return [lo, hi]
    if fmt == "i16":
        return [struct.unpack(">H", struct.pack(">h", max(-32768, min(32767, round(value)))))[0]]
    return [max(0, min(65535, round(value)))]


def value(fmt, regs):
    if fmt == "f32":
        return struct.unpack(">f", struct.pack(">HH", *regs))[0]
    if fmt == "f32-swapped":
        return struct.unpack(">f", struct.pack(">HH", regs[1], regs[0]))[0]
    if fmt == "i16":
        return struct.unpack(">h", struct.pack(">H", regs[0]))[0]
    return regs[0]


def width(fmt):
    return 2 if fmt.startswith("f32") else 1


class Box:
    """The balloon behind the registers, advanced in real time."""

    def __init__(self, scene, slow_every, slow_seconds):
        self.scene = scene
        self.cfg = scene["plant"]["modbus"]
        self.model = plant.Balloon(scene)
        t0, self.phi0 = plant.units(scene)
        # Seconds of wall clock per unit of the balloon's time: the plant's
        # realtime.time_scale slows the balloon as it slows the loop.
        self.t0 = t0 * scene["realtime"]["time_scale"]
        eq = plant.lambda_eq(self.model, scene["load"]["v_dc"])
        self.l, self.v = scene["initial"].get("lambda1", eq), scene["initial"]["lambda1_dot"]
        self.h = scene["run"]["tick"] / scene["run"]["substeps"]
        # The DAC starts at the DC voltage's register value, which holds the
        # balloon at rest at λ_eq until the plant takes over (as a rig is
        # readied before a run); the plant's activate then writes the safe
        # voltage, and the first command follows a tick later.
        amp = self.cfg["amplifier"]
        self.dac_units = scene["load"]["v_dc"] * self.phi0 / amp["gain"] / amp["volts_per_unit"]
        self.last = time.monotonic()
        self.requests = 0
        self.slow_every, self.slow_seconds = slow_every, slow_seconds
        self.diverged = None

    def phi(self):
        amp = self.cfg["amplifier"]
        return self.dac_units * amp["volts_per_unit"] * amp["gain"] / self.phi0

    def advance(self):
        now = time.monotonic()
        left = (now - self.last) / self.t0
        self.last = now
        phi = self.phi()
        while left > 0.0 and self.diverged is None:
            step = min(self.h, left)
            self.l, self.v = plant.rk4_tick(self.model.accel, self.l, self.v, phi, step, 1)
            self.diverged = self.model.outside_domain(self.l, self.v)
            left -= step

    def sensor_registers(self):
        s = self.cfg["sensor"]
        raw = (self.l - s["offset"]) / s["scale"] if self.diverged is None else float("nan")
        return words(s["format"], raw)

    async def action(self, fc, start, address, count, registers, set_values):
        if set_values is None:
            # A reading (function 3, or 23's read after its write).
            self.requests += 1
            if self.slow_every and self.requests % self.slow_every == 0:
                await asyncio.sleep(self.slow_seconds)
        self.advance()
        amp = self.cfg["amplifier"]
        if set_values is not None and address <= amp["register"] < address + count:
            i = amp["register"] - address
            self.dac_units = value(amp["format"], set_values[i : i + width(amp["format"])])
        s = self.cfg["sensor"]
        at = s["register"] - start
        if 0 <= at and at + width(s["format"]) <= len(registers):
            registers[at : at + width(s["format"])] = self.sensor_registers()
        return None


async def serve(args):
    with open(args.scene, "rb") as f:
        scene = tomllib.load(f)
    box = Box(scene, args.slow_every, args.slow_seconds)
    cfg = scene["plant"]["modbus"]
    s, amp = cfg["sensor"], cfg["amplifier"]
    kinds = {"f32": DataType.REGISTERS, "f32-swapped": DataType.REGISTERS}
    device = SimDevice(
        id=0,
        simdata=[
            SimData(s["register"], count=width(s["format"]), values=box.sensor_registers(),
                    datatype=kinds.get(s["format"], DataType.REGISTERS)),
            SimData(amp["register"], count=width(amp["format"]), values=words(amp["format"], box.dac_units),
                    datatype=DataType.REGISTERS),
        ],
        action=box.action,
    )
    server = ModbusTcpServer(device, address=("127.0.0.1", args.port))
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    task = asyncio.create_task(server.serve_forever())

    async def follow():
        # Keep the balloon near the present while no requests come, so
        # that the first one need not integrate a long idle stretch (a
        # request advances it too, so this waits long between its steps).
        while True:
            box.advance()
            await asyncio.sleep(0.005)

    follower = asyncio.create_task(follow())
    await asyncio.sleep(0.2)
    # A collection of the older generations stops the box for milliseconds,
    # several ticks: the server allocates little, so it goes without.
    gc.collect()
    gc.freeze()
    gc.disable()
    # A DAQ box answers in its own time, whatever else the computer runs:
    # on two cores shared with the plant and the controller, the server at
    # normal priority answered in 0.46 ms (p50) and 1.3 ms (p99), two ticks.
    # Real-time priority where the system allows it (root), else a nicer one.
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except (AttributeError, PermissionError, OSError):
        try:
            os.nice(-10)
        except OSError:
            print("modbus_daq: running at normal priority", file=sys.stderr)
    with open(args.ready, "w") as f:
        f.write(f"{os.getpid()}\n")
    await stop.wait()
    follower.cancel()
    await server.shutdown()
    task.cancel()


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", required=True)
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--ready", required=True)
    p.add_argument("--slow-every", type=int, default=0)
    p.add_argument("--slow-seconds", type=float, default=0.0)
    asyncio.run(serve(p.parse_args()))


if __name__ == "__main__":
    sys.exit(main())
