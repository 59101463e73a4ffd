#!/usr/bin/env python3
"""A client that holds connections open without ever finishing a request, for the edge tests:
--connections of them stall in their headers, and --bodies more send a request's headers without
a token and never its body. A connection the console closes is opened again at once, until
--seconds have passed.

  stall.py --addr 127.0.0.1:PORT --connections 1000 --bodies 100 --seconds 30

Prints "opened N" once N connections have been opened, then "closed M" every second (how many
the console has closed so far).
"""

import argparse
import asyncio
import resource
import time


async def hold(host, port, body, stats, until):
    while time.monotonic() < until:
        try:
            reader, writer = await asyncio.open_connection(host, port)
        except OSError:
            await asyncio.sleep(0.05)
            continue
        stats["opened"] += 1
        if not body:
            writer.write(b"GET /api/state HTTP/1.1\r\nHost: x\r\nX-Stalled: ")
        else:
            writer.write(b"POST /api/setpoints HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 4096\r\n\r\n{")
        try:
            await writer.drain()
            # Until the console closes it (an answer is read and ignored).
            while time.monotonic() < until:
                data = await asyncio.wait_for(reader.read(4096), timeout=max(0.01, until - time.monotonic()))
                if not data:
                    break
        except (OSError, asyncio.TimeoutError):
            pass
        stats["closed"] += 1
        writer.close()


async def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--addr", required=True)
    ap.add_argument("--connections", type=int, default=1000)
    ap.add_argument("--bodies", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    total = args.connections + args.bodies
    resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, max(soft, total + 64)), hard))
    host, port = args.addr.rsplit(":", 1)
    until = time.monotonic() + args.seconds
    stats = {"opened": 0, "closed": 0}
    tasks = [asyncio.create_task(hold(host, int(port), k >= args.connections, stats, until)) for k in range(total)]
    said = False
    while time.monotonic() < until:
        await asyncio.sleep(0.1 if not said else 1.0)
        if not said and stats["opened"] >= total:
            print(f"opened {stats['opened']}", flush=True)
            said = True
        elif said:
            print(f"closed {stats['closed']}", flush=True)
    for t in tasks:
        t.cancel()


if __name__ == "__main__":
    asyncio.run(main())
