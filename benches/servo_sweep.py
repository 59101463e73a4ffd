#!/usr/bin/env python3
"""The servo's lockstep moves over the four robots, against the time-optimal input (#28).

One robot and five targets are too few to judge a change to the servo's law: in lockstep a
small change moves single targets by a second either way. This runs, on the default robot and on
each perturbed robot under config/robots/ (a softer, better-damped body; slower valves; moved
targets):
- `softarm reproduce fig11 --target all`: the 50 px step after settling, on each of the five
  targets;
- `softarm bench servo --json`: the four wall targets from a vented arm.

It keeps the lockstep moves only (the simulator's virtual clock: the same code gives the same
figures, loaded machine or not), each as settled / its time-optimal input from the same state,
and prints them robot by robot, then over all moves: how many settled, how many within #28's
1.3x, the median ratio and the mean settling time. An unsettled move counts as 4 s.

    .venv/bin/python benches/servo_sweep.py --softarm target/debug/softarm [--config law.toml] [--jobs 2]

`--config` layers a file over every robot (for example `[servo] law = "ibvs"`), so that two laws
or two builds can be compared on the same moves. `--jobs 2` runs two robots at once.
"""

import argparse
import concurrent.futures
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
ROBOTS = ["default", "soft-damped", "slow-valves", "moved-targets"]
TARGETS = ["red", "blue", "yellow", "orange", "green"]
UNSETTLED_S = 4.0
GOAL = 1.3


def run(softarm, robot, extra, out):
    """One robot's moves: [(kind, target, settled_s or None, optimum_s or None)]."""
    config = [] if robot == "default" else ["--config", str(ROOT / "config" / "robots" / f"{robot}.toml")]
    for e in extra:
        config += ["--config", e]
    fig11 = out / robot / "fig11"
    fig11.mkdir(parents=True, exist_ok=True)
    for args in (
        ["reproduce", "fig11", "--target", "all", "--out", str(fig11)],
        ["bench", "servo", "--seconds", "5", "--json"],
    ):
        done = subprocess.run([softarm, *config, *args], capture_output=True, text=True, cwd=ROOT)
        if done.returncode != 0:
            tail = done.stderr.strip().splitlines()[-1:] or ["(no message)"]
            raise SystemExit(f"{robot}: softarm {' '.join(args[:2])} failed: {tail[0]}")
        if args[0] == "bench":
            bench = json.loads(done.stdout)
    moves = []
    for t in TARGETS:
        d = json.loads((fig11 / t / "summary.json").read_text())
        moves.append(("step", t, d["servo"]["settle_s"], d["optimum"]["settle_s"]))
    for o in bench["optima"]:
        moves.append(("vented", o["target"], o["settled_s"], o["optimum_s"]))
    return moves


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--softarm", default=str(ROOT / "target" / "debug" / "softarm"))
    ap.add_argument("--config", action="append", default=[], help="a file layered over every robot")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", help="where the figures go (a temporary directory if not given)")
    args = ap.parse_args()
    if args.jobs < 1:
        sys.exit("--jobs must be at least 1")
    if not pathlib.Path(args.softarm).is_file():
        sys.exit(f"no softarm binary at {args.softarm}: build it, or pass --softarm")
    out = pathlib.Path(args.out or tempfile.mkdtemp(prefix="servo-sweep-"))
    with concurrent.futures.ThreadPoolExecutor(max_workers=args.jobs) as pool:
        runs = dict(zip(ROBOTS, pool.map(lambda r: run(args.softarm, r, args.config, out), ROBOTS)))
    ratios, times, settled = [], [], 0
    for robot, moves in runs.items():
        cells = []
        for kind, target, s, opt in moves:
            cells.append(f"{kind} {target} {'-' if s is None else f'{s:.2f}'}/{'-' if opt is None else f'{opt:.2f}'}")
            settled += s is not None
            times.append(UNSETTLED_S if s is None else s)
            if s is not None and opt:
                ratios.append(s / opt)
            else:
                ratios.append(UNSETTLED_S / opt if opt else float("inf"))
        print(f"{robot}: " + "; ".join(cells))
    n = len(times)
    print(
        f"{n} lockstep moves: {settled} settled; {sum(r <= GOAL for r in ratios)} within {GOAL}x of their optimum; "
        f"median ratio {statistics.median(ratios):.2f}; mean settled {statistics.mean(times):.2f} s (unsettled as {UNSETTLED_S:.0f} s)"
    )
    print(f"figures in {out}")


if __name__ == "__main__":
    main()
