#!/usr/bin/env python3
"""How long the kernel takes to tell that a killed plant-emu is dead, by each of the two signals the peer-death
watcher uses (rt/os/src/peer.rs): its life lock (a robust pthread mutex plant-emu holds in its life segment,
rt/os/src/life.rs: released by the kernel at the start of the exit) and a pidfd of the process (readable once the
exit is complete, after the mlocked address space was torn down). With and without rt.mlockall.

usage: benches/scripts/exit_latency.py [--trials N] [--plant-emu PATH]
Needs a release build (target/release/plant-emu) and glibc. Prints the sorted latencies in ms per setting; no
assertion (docs/faults.md, "The watchdog").
"""
import argparse
import ctypes
import mmap
import os
import select
import subprocess
import tempfile
import threading
import time

here = os.path.dirname(os.path.abspath(__file__))
ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("--trials", type=int, default=8, help="kills per setting (default 8)")
ap.add_argument("--plant-emu", default=os.path.join(here, "..", "..", "target", "release", "plant-emu"))
args = ap.parse_args()
# Like the watcher thread (SCHED_FIFO 1): a best-effort waiter's wake-up waits behind whatever else runs.
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
except PermissionError:
    print("(no SCHED_FIFO: wake-ups of this script compete with the load; figures are upper bounds)")
libc = ctypes.CDLL("libc.so.6", use_errno=True)
EOWNERDEAD = 130
# rt/os/src/life.rs: magic[8], version u32, mutex_bytes u32, then two slots {pthread_mutex_t (40 B), pid i32} of 48 B.
PLANT_MUTEX_OFFSET = 16 + 48


def segment_path(root: str, prefix: str) -> str:
    """rt/os/src/life.rs segment_path: readable part of the prefix and FNV-1a 64 of root, NUL, prefix."""
    readable = "".join(c if (c.isascii() and c.isalnum()) or c in "-_" else "_" for c in prefix[:64])
    h = 0xCBF29CE484222325
    for b in root.encode() + b"\0" + prefix.encode():
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"/dev/shm/turret-life.{readable}.{h:016x}"


def trial(mlock: bool, i: int) -> tuple[float, float]:
    d = tempfile.mkdtemp(prefix="exit-latency-")
    cfg = os.path.join(d, "c.toml")
    prefix = f"exitlat-{os.getpid()}-{i}-{mlock}"
    with open(cfg, "w") as f:
        f.write(f'[rt]\nmlockall = {str(mlock).lower()}\nservice_prefix = "{prefix}"\n')
    p = subprocess.Popen([args.plant_emu, "--config", cfg, "--out", d, "--duration-s", "30"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(0.7)  # past its set-up: ticking, locked, holding its life lock, serving
    path = segment_path("", prefix)
    fd_seg = os.open(path, os.O_RDWR)
    seg = mmap.mmap(fd_seg, 4096)
    buf = (ctypes.c_char * 4096).from_buffer(seg)
    mutex = ctypes.c_void_p(ctypes.addressof(buf) + PLANT_MUTEX_OFFSET)
    got = {}

    def waiter():
        r = libc.pthread_mutex_lock(mutex)  # blocks (GIL released) until the holder dies
        got["t"] = time.monotonic()
        got["r"] = r
        if r == EOWNERDEAD:
            libc.pthread_mutex_consistent(mutex)
        libc.pthread_mutex_unlock(mutex)

    th = threading.Thread(target=waiter)
    th.start()
    time.sleep(0.05)  # the waiter is blocked in the kernel
    fd = os.pidfd_open(p.pid)
    t0 = time.monotonic()
    os.kill(p.pid, 9)
    select.select([fd], [], [], 5)
    t1 = time.monotonic()
    th.join(5)
    p.wait()
    os.close(fd)
    del buf
    seg.close()
    os.close(fd_seg)
    os.unlink(path)
    if got.get("r") != EOWNERDEAD:
        raise SystemExit(f"the life lock did not report the death (pthread_mutex_lock returned {got.get('r')})")
    return (got["t"] - t0) * 1e3, (t1 - t0) * 1e3


for mlock in (True, False):
    xs = [trial(mlock, i) for i in range(args.trials)]
    lock = sorted(a for a, _ in xs)
    pidfd = sorted(b for _, b in xs)
    name = f"rt.mlockall = {str(mlock).lower():5}"
    print(f"{name}  kill -9 -> life lock EOWNERDEAD, ms: " + " ".join(f"{x:.2f}" for x in lock))
    print(f"{name}  kill -9 -> pidfd readable,     ms: " + " ".join(f"{x:.2f}" for x in pidfd))
