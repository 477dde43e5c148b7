#!/usr/bin/env python3
"""How long the kernel takes to report a killed plant-emu as dead (kill -9 -> its pidfd readable), with and
without rt.mlockall: the floor under the peer-death watcher's detection time (README, the watchdog section).

usage: benches/scripts/exit_latency.py [--trials N] [--plant-emu PATH]
Needs a release build (target/release/plant-emu). Prints the sorted latencies in ms per setting; no assertion.
"""
import argparse
import os
import select
import subprocess
import tempfile
import time

here = os.path.dirname(os.path.abspath(__file__))
ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("--trials", type=int, default=8, help="kills per setting (default 8)")
ap.add_argument("--plant-emu", default=os.path.join(here, "..", "..", "target", "release", "plant-emu"))
args = ap.parse_args()


def trial(mlock: bool, i: int) -> float:
    d = tempfile.mkdtemp(prefix="exit-latency-")
    cfg = os.path.join(d, "c.toml")
    with open(cfg, "w") as f:
        f.write(f'[rt]\nmlockall = {str(mlock).lower()}\nservice_prefix = "exitlat-{os.getpid()}-{i}-{mlock}"\n')
    p = subprocess.Popen([args.plant_emu, "--config", cfg, "--out", d, "--duration-s", "30"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(0.7)  # past its set-up: ticking, locked, serving
    fd = os.pidfd_open(p.pid)
    t0 = time.monotonic()
    os.kill(p.pid, 9)
    select.select([fd], [], [], 5)
    t1 = time.monotonic()
    p.wait()
    os.close(fd)
    return (t1 - t0) * 1e3


for mlock in (True, False):
    xs = sorted(trial(mlock, i) for i in range(args.trials))
    print(f"rt.mlockall = {str(mlock).lower():5}  kill -9 -> pidfd readable, ms: " + " ".join(f"{x:.2f}" for x in xs))
