#!/usr/bin/env python3
"""A pneumatic plant behind a pymodbus server: the DAQ of config/hardware.toml, written
independently of softarm's Modbus code, for the end-to-end tests.

Four chambers whose pressures follow the valve voltages (a first-order fill from a 60 kPa
supply through the inlet, and a vent through the exhaust), MPX5100DP outputs on AIN0-AIN3
(float32 volts, big-endian, input registers 0-7), valves on DAC0/DAC1 (holding 1000-1003) and
TDAC0-TDAC5 (holding 30000-30011), the supply on holding 2010, the vacuum on 2011, and the T7's
watchdog registers at 61600-61621. Addresses outside the map answer ILLEGAL_ADDRESS.

It writes its state as JSON to --state every 20 ms: the outputs it holds (a DAQ keeps its last
outputs when its master dies), the chambers' pressures and the masters connected.

  pneumatic_plant.py --port 5020 --state plant.json [--rtu /dev/pts/N] [--fail-reads-after S]
"""

import argparse
import asyncio
import collections
import itertools
import json
import math
import os
import struct
import time

from pymodbus.constants import ExcCodes
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.server.requesthandler import ServerRequestHandler
from pymodbus.simulator import DataType, SimData, SimDevice

SUPPLY_KPA = 60.0
SENSOR_SUPPLY_V = 5.0
# (inlet address, exhaust address, inlet full-scale volts) per chamber: backbone, spam1..3.
VALVES = [(1000, 1002, 5.0), (30000, 30002, 10.0), (30004, 30006, 10.0), (30008, 30010, 10.0)]
SUPPLY_REG, VACUUM_REG = 2010, 2011


def f32_words(value):
    hi, lo = struct.unpack(">HH", struct.pack(">f", value))
    return [hi, lo]


def words_f32(hi, lo):
    return struct.unpack(">f", struct.pack(">HH", hi, lo))[0]


class Plant:
    def __init__(self, fail_reads_after, fill_per_s):
        self.fill_per_s = fill_per_s
        self.hr = {}
        self.p_kpa = [0.0] * 4
        self.started = time.monotonic()
        self.fail_reads_after = fail_reads_after
        self.reads = 0
        self.writes = 0
        # The Modbus TCP server, once it runs: its open connections are part of the state.
        self.server = None
        # The last writes, each with the connection that made it (for a test that must say who
        # wrote what it finds), and the connection whose request is being served.
        self.recent_writes = collections.deque(maxlen=24)
        self.serving = None
        # Per connection, in the order they came: its first writes, and how many of its writes
        # opened an inlet.
        self.first_writes = {}
        self.inlet_openings = {}
        self.opening_writes = []

    def volts(self, address):
        if address not in self.hr or address + 1 not in self.hr:
            return 0.0
        v = words_f32(self.hr[address], self.hr[address + 1])
        return v if math.isfinite(v) else 0.0

    def step(self, dt):
        supply_open = self.hr.get(SUPPLY_REG, 0) != 0
        for i, (inlet, exhaust, full) in enumerate(VALVES):
            u_in = min(max(self.volts(inlet) / full, 0.0), 1.0)
            u_out = min(max(self.volts(exhaust) / full, 0.0), 1.0)
            # dp/dt = a (supply - p) - b p, solved exactly over the step: the pressure moves
            # toward its equilibrium a supply / (a + b) and never past it, whatever the step.
            a = self.fill_per_s * u_in if supply_open else 0.0
            b = 6.0 * u_out
            if a + b > 0.0:
                p_eq = a * SUPPLY_KPA / (a + b)
                self.p_kpa[i] = p_eq + (self.p_kpa[i] - p_eq) * math.exp(-(a + b) * dt)

    async def action(self, function_code, start_address, address, count, registers, set_values):
        if function_code == 4:
            self.reads += 1
            if self.fail_reads_after is not None and time.monotonic() - self.started > self.fail_reads_after:
                return ExcCodes.DEVICE_FAILURE
            for i in range(4):
                volts = SENSOR_SUPPLY_V * (0.009 * self.p_kpa[i] + 0.04)
                hi, lo = f32_words(volts)
                for a, w in ((2 * i, hi), (2 * i + 1, lo)):
                    if address <= a < address + count:
                        registers[a - start_address] = w
        elif set_values is not None and function_code in (6, 16):
            self.writes += 1
            self.recent_writes.append(
                [round(time.monotonic() - self.started, 4), self.serving, address, [int(w) for w in set_values]]
            )
            for k, w in enumerate(set_values):
                self.hr[address + k] = int(w)
            first = self.first_writes.setdefault(self.serving, [])
            if len(first) < 16:
                first.append([address, [int(w) for w in set_values]])
            opens = any(address <= inlet < address + len(set_values) and self.volts(inlet) > 0 for inlet, _, _ in VALVES)
            self.inlet_openings[self.serving] = self.inlet_openings.get(self.serving, 0) + int(opens)
            if opens and len(self.opening_writes) < 32:
                self.opening_writes.append(
                    [round(time.monotonic() - self.started, 4), self.serving, address, [int(w) for w in set_values]]
                )
        return None

    def state(self):
        return {
            "time_s": time.monotonic() - self.started,
            # When this state was written, on the wall clock (so that a reader can ask for one
            # newer than an event of its own, whatever the plant's scheduling).
            "written_unix_s": time.time(),
            "pressure_kpa": self.p_kpa,
            "valve_v": {str(a): self.volts(a) for pair in VALVES for a in pair[:2]},
            "supply": self.hr.get(SUPPLY_REG, 0),
            "vacuum": self.hr.get(VACUUM_REG, 0),
            "watchdog": [self.hr.get(a, 0) for a in (61600, 61601, 61604, 61605, 61620, 61621)],
            "reads": self.reads,
            "writes": self.writes,
            # Masters connected now (TCP; None over RTU). A master killed mid-request leaves
            # its last request to be served after it is gone: a reader that must see the
            # outputs settle waits for this to fall to 0, and for a state written after that.
            "connections": None if self.server is None else len(self.server.active_connections),
            # [time_s, connection, first address, words] of the last writes.
            "recent_writes": list(self.recent_writes),
            # {connection: [[first address, words], ...]}: each connection's first 16 writes.
            "first_writes": self.first_writes,
            # {connection: how many of its writes left an inlet open}.
            "inlet_openings": self.inlet_openings,
            # [time_s, connection, first address, words] of the first 32 writes that did.
            "opening_writes": self.opening_writes,
        }


async def physics(plant, state_path):
    last = time.monotonic()
    last_dump = 0.0
    while True:
        await asyncio.sleep(0.001)
        now = time.monotonic()
        # Exact over any step: a starved process that wakes late still lands where the chamber
        # would be on the wall clock, as a real one is, neither short of it nor past it.
        plant.step(now - last)
        last = now
        if state_path and now - last_dump > 0.02:
            last_dump = now
            tmp = state_path + ".tmp"
            with open(tmp, "w") as f:
                json.dump(plant.state(), f)
            os.replace(tmp, state_path)


def serve_naming_the_connection(plant):
    """Has the plant know which connection each request it serves came from."""
    handle = ServerRequestHandler.handle_request
    # pymodbus names a connection by id(), which a later connection can reuse: number them.
    serials = itertools.count(1)

    async def handle_request(self):
        if not hasattr(self, "plant_serial"):
            self.plant_serial = f"connection {next(serials)}"
        plant.serving = self.plant_serial
        await handle(self)

    ServerRequestHandler.handle_request = handle_request


def device(plant):
    regs = DataType.REGISTERS
    hr = [
        SimData(1000, count=4, values=0, datatype=regs),
        SimData(2010, count=2, values=0, datatype=regs),
        SimData(30000, count=12, values=0, datatype=regs),
        SimData(61600, count=22, values=0, datatype=regs),
    ]
    ir = [SimData(0, count=8, values=0, datatype=regs)]
    bits = [SimData(0, count=1, values=False, datatype=DataType.BITS)]
    return SimDevice(1, simdata=(bits, list(bits), hr, ir), action=plant.action)


async def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, default=5020)
    ap.add_argument("--state", default="")
    ap.add_argument("--rtu", default="", help="serve Modbus RTU on this serial device instead of TCP")
    ap.add_argument("--baud", type=int, default=115200)
    ap.add_argument("--fail-reads-after", type=float, default=None, help="answer DEVICE_FAILURE to sensor reads after S seconds")
    ap.add_argument("--fill-per-s", type=float, default=6.0, help="the inlet's conductance: dp/dt = this * u (supply - p), 1/s")
    args = ap.parse_args()
    plant = Plant(args.fail_reads_after, args.fill_per_s)
    serve_naming_the_connection(plant)
    if args.rtu:
        server = ModbusSerialServer(device(plant), port=args.rtu, baudrate=args.baud)
    else:
        server = ModbusTcpServer(device(plant), address=("127.0.0.1", args.port))
        plant.server = server
    print(f"plant: serving on {'rtu ' + args.rtu if args.rtu else f'tcp 127.0.0.1:{args.port}'}", flush=True)
    await asyncio.gather(server.serve_forever(), physics(plant, args.state))


if __name__ == "__main__":
    asyncio.run(main())
