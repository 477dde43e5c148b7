#!/usr/bin/env python3
"""Example turret-arc driver in Python: the paper's truth plant ("Adaptive Robust Control for Pointing Tracking
of Marching Turret-Barrel", equations (1a)+(5) for the turret, (1b)+(17) with the linkage (12)-(15) for the
barrel, the time-varying parameters and disturbances and the road excitation of Section VI), integrated by
one classical RK4 step per period with the command held, behind the wire contract of docs/driver-contract.md.

It takes plant-emu's arguments, so `turret run --plant "python3 drivers/python/truth_plant.py"` starts it in
plant-emu's place. Two modes:
  clocked (default)  one tick per period on CLOCK_MONOTONIC's grid t_k = k T; the command answering state k-1
                     and published before t_k is latched at t_k; a missing command holds the previous one; after
                     plant.watchdog_periods ticks without one, the safe command (plant.safe_command) is applied.
  --lockstep         no clocks: the plant advances one period per command answering its current state.
Stops on END_OF_RUN, SIGINT/SIGTERM or --max-duration-s. Exit 0 ok, 1 failure, 2 refusal (a foreign service,
a bad argument), 4 after the safe stop of a divergence (its last finite state republished flagged DIVERGED
with the safe command until END_OF_RUN or plant.watchdog_periods, as plant-emu does). Writes <out>/plant-status.json like plant-emu and, clocked, its measured wake-up latency to
<out>/python-driver-wake.json.
"""

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import turret_driver as td  # noqa: E402

# The components of z = [th1, th1', th2, th2'] as plant-emu names them in its divergence fault.
QUANTITIES = (("th1", "turret angle"), ("th1_dot", "turret rate"), ("th2", "barrel angle"), ("th2_dot", "barrel rate"))

try:
    import tomllib
except ImportError:  # Python < 3.11
    tomllib = None

NAME = "truth_plant.py"


def eprint(msg):
    print("%s: %s" % (NAME, msg), file=sys.stderr, flush=True)


# --- configuration -------------------------------------------------------------------------------------------


def load_config(path):
    """The full effective configuration: the file `turret run` writes (config.toml), or `turret config FILE`'s
    output when the file only overrides some keys (the defaults live in the Rust binary)."""
    turret = os.environ.get("TURRET_BIN") or os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "..", "..", "target", "release", "turret"
    )
    text = None
    if os.path.isfile(turret):
        cmd = [turret, "config"] + ([path] if path else [])
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(refuse("configuration refused: %s" % r.stderr.strip()))
        text = r.stdout
    elif path:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    else:
        raise SystemExit(refuse("--config FILE is needed (no turret binary at %s to print the defaults)" % turret))
    if tomllib is None:
        raise SystemExit(refuse("Python >= 3.11 (tomllib) is needed to read the configuration"))
    return tomllib.loads(text)


def refuse(msg):
    eprint(msg)
    return 2



class NonFinite(Exception):
    """A non-finite component of the state within an integration step (its index in z)."""

    def __init__(self, index):
        super().__init__(index)
        self.index = index

class Sinusoid:
    def __init__(self, d):
        self.on = bool(d.get("enabled", False))
        self.a = float(d.get("amplitude", 0.0))
        self.w = float(d.get("freq_rad_s", 0.0))
        self.p = float(d.get("phase_rad", 0.0))

    def value(self, t):
        return self.a * math.sin(self.w * t + self.p) if self.on else 0.0

    def eval3(self, t):
        if not self.on:
            return 0.0, 0.0, 0.0
        s, c = math.sin(self.w * t + self.p), math.cos(self.w * t + self.p)
        return self.a * s, self.a * self.w * c, -self.a * self.w * self.w * s


# --- the truth plant -----------------------------------------------------------------------------------------


class TruthPlant:
    """Joint state z = [th1, th1', th2, th2'] of the turret (1) and the barrel (2)."""

    def __init__(self, cfg):
        # The truth plant: [plant] overlaid by [truth] (the parameters where the truth differs from the
        # controller's nominal model).
        p = dict(cfg["plant"], **cfg.get("truth", {}))
        self.m1, self.m2, self.r1, self.r2 = p["m1_kg"], p["m2_kg"], p["r1_m"], p["r2_m"]
        self.g, self.n, self.kt, self.ke = p["g_m_s2"], p["n_gear"], p["kt_nm_per_a"], p["ke_v_s_per_rad"]
        self.j, self.bm, self.ba, self.bb = p["j_kg_m2"], p["bm_nm_s_per_rad"], p["ba_nm_s_per_rad"], p["bb_nm_s_per_rad"]
        self.la, self.ldt, self.a0 = p["la_m"], p["ldt_m"], p["a0_rad"]
        # The linkage constants of (19): ball screw (lead ph, gear n~, efficiency eta) driving the cylinder.
        k = 4.0 * math.pi**2 * p["eta"] * p["n_tilde"] ** 2 * p["la_m"] * p["ldt_m"] ** 2 / p["ph_m"] ** 2
        self.s1 = 2.0 * math.pi * p["eta"] * p["n_tilde"] * p["ldt_m"] * p["km_nm_per_a"] / p["ph_m"]
        self.s2 = k * (p["ja_kg_m2"] + p["jb_kg_m2"])
        self.s3 = k
        u = cfg["scenario"]["uncertainty"]
        self.unc = {key: Sinusoid(u[key]) for key in ("j_rel", "bm_rel", "ba_rel", "bb_rel", "dt_nm", "d1_nm", "d2_nm", "ft_nm")}
        sc = cfg["scenario"]
        self.road = [Sinusoid(sc["road1"]), Sinusoid(sc["road2"])]
        self.period_s = cfg["rt"]["period_ns"] * 1e-9
        self.steps = 0
        b1, b1d, _ = self.road[0].eval3(0.0)
        b2, b2d, _ = self.road[1].eval3(0.0)
        th0, thd0 = sc["theta_hat0_rad"], sc["theta_hat_dot0_rad_s"]
        # Measured angles are base-space th_hat = th + thb: the joints start at th_hat(0) - thb(0).
        self.z = [th0[0] - b1, thd0[0] - b1d, th0[1] - b2, thd0[1] - b2d]

    def time_s(self):
        return self.steps * self.period_s

    def derivative(self, t, z, u):
        un = self.unc
        j = self.j * (1.0 + un["j_rel"].value(t))
        bm = self.bm * (1.0 + un["bm_rel"].value(t))
        ba = self.ba * (1.0 + un["ba_rel"].value(t))
        bb = self.bb * (1.0 + un["bb_rel"].value(t))
        dt, d1 = un["dt_nm"].value(t), un["d1_nm"].value(t)
        d2 = un["d2_nm"].value(t) + un["ft_nm"].value(t)
        _, th1d, th2, th2d = z
        m1, m2, r1, r2 = self.m1, self.m2, self.r1, self.r2
        n2 = self.n * self.n
        sin2, cos2 = math.sin(th2), math.cos(th2)
        # Turret: inertia of hull, barrel and the motor through the gear; tau1 from (5) with back-EMF.
        m1_eff = 0.5 * m1 * r1 * r1 + m2 * r1 * r1 + m2 * r1 * r2 * cos2 + m2 * r2 * r2 * cos2 * cos2 / 3.0 + j * n2
        g1 = m2 * r1 * r2 * sin2 + m2 * r2 * r2 * math.sin(2.0 * th2) / 3.0
        tau1 = g1 * th1d * th2d - (self.ke + bm) * n2 * th1d + self.kt * self.n * u[0] - (d1 - dt)
        th1dd = tau1 / m1_eff
        # Barrel: electric cylinder of length L between its pivots, phi = th2 + a0, law of cosines (12).
        phi = th2 + self.a0
        sp, cp = math.sin(phi), math.cos(phi)
        la, ldt = self.la, self.ldt
        L = math.sqrt(la * la + ldt * ldt - 2.0 * la * ldt * cp)
        inertia = m2 * r2 * r2 / 3.0 + self.s2 * sp / L
        rhs = (
            self.s2 * la * ldt * sp * sp / (L * L * L) * th2d * th2d
            - self.s2 * cp / L * th2d * th2d
            - self.s3 * (ba + bb) * sp / L * th2d
            - 0.5 * g1 * th1d * th1d
            - 0.5 * m2 * self.g * r2 * cos2
            - d2
            + self.s1 * u[1]
        )
        return [z[1], th1dd, z[3], rhs / inertia]

    @staticmethod
    def finite_stage(z):
        """z, or NonFinite naming its first non-finite component: Python's math.sin raises on an infinite angle
        where the Rust plant's sin gives NaN, so a stage that overflowed must end the step before it is used."""
        for i, v in enumerate(z):
            if not math.isfinite(v):
                raise NonFinite(i)
        return z

    def step(self, u):
        """One RK4 step over a period with u held; False (nothing changed) on a non-finite result or stage, whose
        first non-finite component of z is then `nonfinite` (th2 for an angle whose sine Python cannot take)."""
        h, t, z = self.period_s, self.time_s(), self.z
        try:
            k1 = self.derivative(t, z, u)
            z2 = [z[i] + 0.5 * h * k1[i] for i in range(4)]
            k2 = self.derivative(t + 0.5 * h, self.finite_stage(z2), u)
            z3 = [z[i] + 0.5 * h * k2[i] for i in range(4)]
            k3 = self.derivative(t + 0.5 * h, self.finite_stage(z3), u)
            z4 = [z[i] + h * k3[i] for i in range(4)]
            k4 = self.derivative(t + h, self.finite_stage(z4), u)
        except NonFinite as e:
            self.nonfinite = e.index
            return False
        except ValueError:
            # math.sin / math.cos of an infinite angle (th2 itself, or 2 th2 beyond the largest float): the only
            # domain error here (the cylinder's length squared is at least (la - ldt)^2), so th2 diverged.
            self.nonfinite = 2
            return False
        nxt = [z[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(4)]
        bad = [i for i, v in enumerate(nxt) if not math.isfinite(v)]
        if bad:
            self.nonfinite = bad[0]
            return False
        self.z = nxt
        self.steps += 1
        return True

    def sample(self, s):
        """Fills the model part of a StateSample (encoders and IMU)."""
        t = self.time_s()
        b1, b1d, b1dd = self.road[0].eval3(t)
        b2, b2d, b2dd = self.road[1].eval3(t)
        s.step, s.t_s = self.steps, t
        s.theta_rad[:] = [self.z[0], self.z[2]]
        s.theta_dot_rad_s[:] = [self.z[1], self.z[3]]
        s.theta_bar_rad[:] = [b1, b2]
        s.theta_bar_dot_rad_s[:] = [b1d, b2d]
        s.theta_bar_ddot_rad_s2[:] = [b1dd, b2dd]
        return s


# --- the driver ------------------------------------------------------------------------------------------------


def finite(c):
    return math.isfinite(c.u_v[0]) and math.isfinite(c.u_v[1])


class Driver:
    def __init__(self, plant, ports, cfg, faults=None):
        self.plant, self.ports = plant, ports
        self.faults = faults or set()  # test-only deliberate contract breaches (tests/python/broken_driver.py)
        self.safe_zero = cfg["plant"].get("safe_command", "zero") == "zero"
        self.watchdog = max(1, int(cfg["plant"]["watchdog_periods"]))
        self.u_hold = [0.0, 0.0]
        self.started = False
        self.without = 0
        self.peer_lost = False
        self.round_trip = None
        self.seq = 0
        self.wake_ns = 0
        self.counters = dict.fromkeys(
            ("deadline_misses", "safe_commands", "rejected_commands", "overrun_skips", "peer_losses", "publish_failures"), 0
        )
        self.events = []
        self.wakes = []
        # Set once the integration diverged: the safe stop (waited periods, whether END_OF_RUN came).
        self.divergence = None

    def state(self, seq, applied, flags):
        s = self.plant.sample(td.StateSample())
        s.seq = seq
        s.applied_u_v[:] = applied
        s.plant_wake_ns = self.wake_ns
        s.round_trip_ns = self.round_trip or 0
        s.flags = flags | (0 if self.started else td.STATE_FROZEN) | (td.STATE_SAFE_APPLIED if self.peer_lost else 0)
        if self.round_trip is not None:
            s.flags |= td.STATE_ROUND_TRIP_VALID
        return s

    def event(self, kind, detail):
        if len(self.events) < 1000:
            self.events.append({"t_s": self.plant.time_s(), "cycle": self.plant.steps, "kind": kind, "detail": detail})

    # The safe stop after a divergence (docs/driver-contract.md "Divergence"): the last finite state is kept,
    # the safe command applied, the state republished flagged DIVERGED until END_OF_RUN or the window.
    def diverge(self):
        q, meaning = QUANTITIES[self.plant.nonfinite]
        self.event(
            "divergence",
            "%s (%s) not finite in the integration after this step (the last finite state); it was published again "
            "flagged DIVERGED with the safe command applied (plant.safe_command), and the plant stopped" % (q, meaning),
        )
        self.divergence = {"quantity": q, "waited": 0, "answered": False}
        self.counters["safe_commands"] += 1
        if self.safe_zero:
            self.u_hold = [0.0, 0.0]
        self.round_trip = None

    def diverged_state(self, seq, flags):
        return self.state(seq, self.u_hold, flags | td.STATE_DIVERGED | td.STATE_SAFE_APPLIED)

    def wait_for_answer(self, end_of_run):
        d = self.divergence
        if end_of_run:
            d["answered"] = True
            return "diverged"
        d["waited"] += 1
        if d["waited"] >= self.watchdog:
            self.event("divergence_unanswered", "no END_OF_RUN for the DIVERGED state within plant.watchdog_periods")
            return "diverged"
        return "diverging"

    def diverged_tick(self, k):
        s = self.diverged_state(k, 0)
        s.t_sample_ns = td.monotonic_ns()
        self.ports.publish_state(s)
        c = self.ports.newest_command()
        return self.wait_for_answer(c is not None and c.flags & td.COMMAND_END_OF_RUN != 0)

    # Lock-step: seq = step, stamps are model time; advance when the command answering seq is there.
    def publish_lockstep(self):
        if self.divergence is not None:
            s = self.diverged_state(self.seq, td.STATE_LOCKSTEP)
        else:
            s = self.state(self.seq, self.u_hold, td.STATE_LOCKSTEP)
        s.t_sample_ns = round(self.plant.time_s() * 1e9)
        self.ports.publish_state(s)

    def lockstep_poll(self):
        if self.divergence is not None:
            end = False
            while True:
                c = self.ports.receive_command()
                if c is None:
                    break
                end = end or c.flags & td.COMMAND_END_OF_RUN != 0
            return self.wait_for_answer(True) if end else "waiting"
        answer = None
        while True:
            c = self.ports.receive_command()
            if c is None:
                break
            if c.flags & td.COMMAND_END_OF_RUN:
                return "end"
            if c.answers_seq == self.seq:
                answer = c
        if answer is None:
            return "waiting"
        if finite(answer):
            nxt = [answer.u_v[0], answer.u_v[1]]
        else:
            self.counters["rejected_commands"] += 1
            self.event("nonfinite_command", "command with NaN/Inf voltage refused")
            nxt = [0.0, 0.0]
        self.started = True
        # c_k answers state k: applied on [t_k+1, t_k+2); [t_k, t_k+1] runs on c_k-1 (the one-sample delay).
        if not self.plant.step(self.u_hold):
            # The DIVERGED state gets the next seq (the controller takes only newer ones).
            self.seq += 1
            self.diverge()
            return "diverging"
        self.u_hold = nxt
        self.seq += 1
        return "advanced"

    # Clocked: one tick per release of the grid.
    def tick(self, k, t_k, wake, skipped):
        self.wake_ns = wake - t_k
        self.wakes.append(self.wake_ns)
        if self.divergence is not None:
            return self.diverged_tick(k)
        if skipped:
            self.counters["overrun_skips"] += skipped
            self.event("overrun", "ticks skipped after an overrun")
        on_time = lambda c: c.answers_seq + 1 == k and c.t_publish_ns < t_k  # noqa: E731
        applied = list(self.u_hold)
        if self.started and skipped:
            # The emulated plant keeps running through our stall: integrate the skipped periods (bounded).
            for _ in range(min(skipped, 1000)):
                if not self.plant.step(self.u_hold):
                    self.diverge()
                    return self.diverged_tick(k)
        first = None
        if not self.started:
            c = self.ports.newest_command()
            if c is not None:
                if c.flags & td.COMMAND_END_OF_RUN:
                    return "end"
                if finite(c) and on_time(c) and not c.flags & td.COMMAND_SAFE_COMMAND:
                    self.started = True
                    first = c
        if self.started and not self.plant.step(self.u_hold):
            self.diverge()
            return self.diverged_tick(k)
        seq = k - 1 if "skip-seq" in self.faults and k % 50 == 49 else k
        s = self.state(seq, applied, 0)
        s.t_sample_ns = td.monotonic_ns()
        self.ports.publish_state(s)

        result = "advanced"
        round_trip = None
        taken = first if first is not None else (self.ports.newest_command() if self.started else None)
        if self.started:
            fresh = False
            if taken is not None:
                if taken.flags & td.COMMAND_END_OF_RUN and "ignore-end" not in self.faults:
                    result = "end"
                if not finite(taken):
                    self.counters["rejected_commands"] += 1
                    self.event("nonfinite_command", "command with NaN/Inf voltage refused")
                elif on_time(taken):
                    fresh = True
                    if taken.t_state_ns:
                        round_trip = max(0, taken.t_publish_ns - taken.t_state_ns)
                    self.u_hold = [taken.u_v[0], taken.u_v[1]]
            if fresh:
                self.without = 0
                if self.peer_lost:
                    self.peer_lost = False
                    self.event("peer_back", "fresh commands again; applying them")
            elif not self.peer_lost:
                self.without += 1
                if self.without >= self.watchdog:
                    self.peer_lost = True
                    self.counters["peer_losses"] += 1
                    self.event("peer_loss", "no fresh command within plant.watchdog_periods; safe command applied")
                else:
                    self.counters["deadline_misses"] += 1
            if self.peer_lost:
                self.counters["safe_commands"] += 1
                if self.safe_zero and "no-safe-state" not in self.faults:
                    self.u_hold = [0.0, 0.0]
        self.round_trip = round_trip if self.started else self.round_trip
        return result


def percentiles(values):
    if not values:
        return {}
    v = sorted(values)
    pick = lambda q: v[min(len(v) - 1, int(math.ceil(q * len(v))) - 1)]  # noqa: E731
    return {"count": len(v), "p50_ns": pick(0.5), "p90_ns": pick(0.9), "p99_ns": pick(0.99), "p99.9_ns": pick(0.999), "max_ns": v[-1]}


def main(argv=None, faults=None):
    ap = argparse.ArgumentParser(prog=NAME, description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", metavar="FILE", default=os.environ.get("TURRET_CONFIG"), help="TOML configuration (turret run passes the run's config.toml)")
    ap.add_argument("--out", metavar="DIR", default=os.environ.get("TURRET_OUT", "."), help="output directory (status file, wake-up latency)")
    ap.add_argument("--service-prefix", metavar="P", default=os.environ.get("TURRET_SERVICE_PREFIX"), help="iceoryx2 service prefix (overrides rt.service_prefix)")
    ap.add_argument("--lockstep", action="store_true", default=os.environ.get("TURRET_LOCKSTEP") == "1", help="no clocks: one period per command")
    ap.add_argument("--duration-s", type=float, metavar="S", help="run length, s (overrides run.duration_s)")
    ap.add_argument("--require-rt", action="store_true", help="refuse (exit 2) when SCHED_FIFO/affinity/mlockall fail")
    ap.add_argument("--max-duration-s", type=float, metavar="S", help="wall-time limit, s (default run.duration_s + 30)")
    try:
        args = ap.parse_args(argv)
    except SystemExit as e:
        return 2 if e.code else 0
    cfg = load_config(args.config)
    if args.service_prefix:
        cfg["rt"]["service_prefix"] = args.service_prefix
    if args.duration_s is not None:
        cfg["run"]["duration_s"] = args.duration_s
    max_s = args.max_duration_s if args.max_duration_s is not None else cfg["run"]["duration_s"] + 30.0
    if not (math.isfinite(max_s) and max_s > 0):
        return refuse("--max-duration-s %s: must be a positive number of seconds" % max_s)
    os.makedirs(args.out, exist_ok=True)

    stop = {"sig": None}

    def on_signal(sig, _frame):
        stop["sig"] = sig

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    rt_failed = []
    rt = cfg["rt"]
    if not args.lockstep:
        rt_failed = td.try_realtime(rt["plant_cpu"], rt["plant_priority"])
        for f in rt_failed:
            eprint(f)
        if rt_failed and (args.require_rt or rt.get("require_rt")):
            return refuse("refusing to run without the RT settings above (--require-rt / rt.require_rt)")
    try:
        ports = td.open_driver_ports(rt["service_prefix"], rt["period_ns"], rt.get("ipc_root_dir", ""), "truth_plant_py")
    except td.ContractError as e:
        return refuse(str(e))
    except RuntimeError as e:
        eprint(str(e))
        return 1

    life = None
    if not args.lockstep and "no-life-lock" not in (faults or set()):
        # The controller then sees this driver's death at its start, not after the kernel's whole exit.
        try:
            life = td.hold_life_lock(rt["service_prefix"], rt.get("ipc_root_dir", ""))
        except OSError as e:
            eprint("no life lock (%s); the controller sees this driver's death by its pidfd only" % e)

    drv = Driver(TruthPlant(cfg), ports, cfg, faults)
    started = time.monotonic()
    exit_reason, code = "completed", 0
    if args.lockstep:
        last_publish = time.monotonic()
        drv.publish_lockstep()
        while stop["sig"] is None:
            if time.monotonic() - started > max_s:
                exit_reason = "max duration"
                break
            r = drv.lockstep_poll()
            if r in ("end", "diverged"):
                break
            if r in ("advanced", "diverging"):
                drv.publish_lockstep()
                last_publish = time.monotonic()
            else:
                # Republish now and then so a controller that joined late gets the current state; in the safe
                # stop each republish without an answer counts against its wait.
                if time.monotonic() - last_publish > 0.01:
                    if drv.divergence is not None and drv.wait_for_answer(False) == "diverged":
                        break
                    drv.publish_lockstep()
                    last_publish = time.monotonic()
                time.sleep(20e-6)
    else:
        ticker = td.Ticker(rt["period_ns"])
        while stop["sig"] is None:
            if time.monotonic() - started > max_s:
                exit_reason = "max duration"
                break
            r = drv.tick(*ticker.wait())
            if r in ("end", "diverged"):
                break
    if stop["sig"] is not None:
        exit_reason, code = "signal %s" % signal.Signals(stop["sig"]).name, 0
    if drv.divergence is not None:
        # The run's end whatever ended the wait, as plant-emu's.
        exit_reason, code = "plant diverged", 4
        eprint(
            "the integration diverged after step %d (t = %s s): %s not finite; the last finite state was published "
            "flagged DIVERGED with the safe command applied, %s; exiting with code 4"
            % (drv.plant.steps, drv.plant.time_s(), drv.divergence["quantity"],
               "the controller answered END_OF_RUN" if drv.divergence["answered"] else "the controller did not answer")
        )
    ports.close()
    if life is not None:
        life.release()

    wake = percentiles(drv.wakes)
    if wake:
        with open(os.path.join(args.out, "python-driver-wake.json"), "w", encoding="utf-8") as f:
            json.dump(wake, f, indent=2)
        eprint(
            "wake-up latency over %d ticks: p50 %.1f us, p99 %.1f us, p99.9 %.1f us, max %.1f us"
            % (wake["count"], wake["p50_ns"] / 1e3, wake["p99_ns"] / 1e3, wake["p99.9_ns"] / 1e3, wake["max_ns"] / 1e3)
        )
    status = {
        "process": "plant",
        "mode": "lockstep" if args.lockstep else "run",
        "rt": {
            "policy": "SCHED_FIFO" if not args.lockstep and not any("SCHED_FIFO" in f for f in rt_failed) else "SCHED_OTHER",
            "priority": 0 if args.lockstep else rt["plant_priority"],
            "cpu": None if args.lockstep else rt["plant_cpu"],
            "mlockall": not args.lockstep and not any("mlockall" in f for f in rt_failed),
            "cpu_dma_latency": False,
            "failures": rt_failed,
        },
        "cycles": drv.plant.steps,
        "counters": dict(drv.counters, lost_records=0, divergences=int(drv.divergence is not None)),
        "faults": drv.events + [{"t_s": 0.0, "cycle": 0, "kind": "rt_setting", "detail": f} for f in rt_failed],
        "exit": exit_reason,
    }
    with open(os.path.join(args.out, "plant-status.json"), "w", encoding="utf-8") as f:
        json.dump(status, f, indent=2)
        f.write("\n")
    return code


if __name__ == "__main__":
    sys.exit(main())
