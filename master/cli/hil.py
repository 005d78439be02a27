"""Hardware-in-the-loop subcommands: ``vrtcosim rig`` (the emulator) and ``vrtcosim rig-ping``."""
from __future__ import annotations

import argparse
import os
import signal
import sys

from vrtcosim.cli import UserError, command
from vrtcosim.cli.run import number_opt, positive_opt
from vrtcosim.files import InputError, read_input
from vrtcosim.units.models import MODELS


def read_key(path):
    """The shared key of a --key-file (bytes, stripped), or None without one."""
    if not path:
        return None
    try:
        key = read_input(path, what="--key-file", max_bytes=64 << 10).strip()  # a regular file, bounded
    except InputError as e:
        raise UserError(str(e)) from None
    if len(key) < 16:
        raise UserError(f"--key-file {path!r}: the key must be at least 16 bytes")
    return key


@command("rig", "serve a unit's physics over the HIL protocol (a stand-in for a test stand)")
def _setup_rig(p: argparse.ArgumentParser):
    p.add_argument("--unit", default="thruster", choices=list(MODELS),
                   help="which unit's physics to serve (default thruster)")
    p.add_argument("--listen", default="udp://127.0.0.1:5555",
                   help="udp://HOST:PORT, tcp://HOST:PORT (masters use socket://HOST:PORT) or pty:// "
                        "(prints the serial:// path to open); port 0 picks a free one (default udp://127.0.0.1:5555)")
    p.add_argument("--noise", type=number_opt("--noise", 0.0), default=0.0, help="white sensor noise, rms per sample [N for the thruster]")
    p.add_argument("--drift", type=number_opt("--drift"), default=0.0, help="linear sensor drift [N/s]")
    p.add_argument("--walk", type=number_opt("--walk", 0.0), default=0.0, help="random-walk sensor drift [N/sqrt(s)]")
    p.add_argument("--sample-rate", type=number_opt("--sample-rate", 0.0, lo_open=True), default=10_000.0, help="load-cell sample rate [Hz] (default 10000)")
    p.add_argument("--latency", type=number_opt("--latency", 0.0), default=0.0, help="extra delay of every MEASUREMENT [s]")
    p.add_argument("--jitter", type=number_opt("--jitter", 0.0), default=0.0, help="plus a uniform random delay in [0, jitter] [s]")
    p.add_argument("--drop", type=float, default=0.0, help="probability of not sending a MEASUREMENT")
    p.add_argument("--corrupt", type=float, default=0.0, help="probability of corrupting a MEASUREMENT (bad CRC)")
    p.add_argument("--watchdog", type=float, default=0.1,
                   help="safe state when no valid COMMAND arrives for this long [s] (default 0.1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and the fault injection (default 0)")
    p.add_argument("--timebase", choices=["sim", "wall"], default="sim",
                   help="interval ends from the COMMANDs' simulation time stamps (sim, default) or the rig's clock")
    p.add_argument("--once", action="store_true", help="exit after the first session's STOP")
    p.add_argument("--idle-exit", type=number_opt("--idle-exit", 0.0), default=0.0, help="exit after this long without a frame [s] (0: never)")
    p.add_argument("--quiet", action="store_true", help="log only the ready line, watchdog trips and errors")
    p.add_argument("--priority", type=int, default=None,
                   help="run under SCHED_FIFO at this priority (1-99; needs root/CAP_SYS_NICE)")
    p.add_argument("--key-file", default=None,
                   help="shared key (a file): every frame carries its HMAC tag; required on a non-loopback --listen")

    def run(args) -> int:
        from vrtcosim.hil.rig import RigServer
        from vrtcosim.hil.transport import LinkError

        if args.priority is not None and hasattr(os, "sched_get_priority_max"):
            lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
            if not lo <= args.priority <= hi:
                raise UserError(f"--priority {args.priority} must be a SCHED_FIFO priority in [{lo}, {hi}]")
        try:
            server = RigServer(args.unit, args.listen, noise=args.noise, drift=args.drift, walk=args.walk,
                               latency=args.latency, jitter=args.jitter, drop=args.drop, corrupt=args.corrupt,
                               watchdog=args.watchdog, seed=args.seed, sample_rate=args.sample_rate,
                               timebase=args.timebase, once=args.once, idle_exit=args.idle_exit, quiet=args.quiet,
                               priority=args.priority, key=read_key(args.key_file))
        except (ValueError, LinkError) as e:
            raise UserError(str(e)) from None

        def _term(signum, frame):  # finish the frame in hand, answer what has arrived, then exit
            server.stop()

        signal.signal(signal.SIGTERM, _term)
        signal.signal(signal.SIGHUP, _term)
        print(f"vrtcosim rig: serving {args.unit} on {server.url} (watchdog {args.watchdog:g} s, "
              f"timebase {args.timebase}, seed {args.seed})", flush=True)
        try:
            stats = server.serve()
        except KeyboardInterrupt:
            stats = server.stats
        finally:
            server.close()
        if not args.quiet:
            print("vrtcosim rig: " + ", ".join(f"{k} {v}" for k, v in stats.items()), file=sys.stderr, flush=True)
        return 0

    return run


@command("rig-ping", "check a rig: HELLO handshake, then N round trips at rest (safe inputs); prints the RTT")
def _setup_ping(p: argparse.ArgumentParser):
    p.add_argument("url", help="the rig's URL (udp://HOST:PORT, serial:///dev/ttyUSB0?baudrate=..., socket://...)")
    p.add_argument("--unit", default="thruster", choices=list(MODELS))
    p.add_argument("--inputs", default=None, help="comma-separated input channels (default: the unit's inputs)")
    p.add_argument("--outputs", default=None, help="comma-separated output channels (default: the unit's outputs)")
    p.add_argument("--count", type=int, default=100, help="round trips (default 100)")
    p.add_argument("--step", type=positive_opt("--step"), default=1e-3,
                   help="step between round trips [s] (default 0.001)")
    p.add_argument("--timeout", type=positive_opt("--timeout"), default=2.0, help="HELLO timeout [s]")
    p.add_argument("--deadline", type=positive_opt("--deadline"), default=None,
                   help="answer deadline [s] (default: half the step)")
    p.add_argument("--key-file", default=None, help="the rig's shared key (a file), if it has one")

    def run(args) -> int:
        from vrtcosim.engine.pacing import Pacer
        from vrtcosim.hil.protocol import Channel, ChannelMap
        from vrtcosim.hil.unit import SAFE_INPUTS, HardwareUnit, spec_variables
        from vrtcosim.units.api import UnitError, to_ns

        if args.count < 1:
            raise UserError(f"--count {args.count} must be >= 1 (round trips)")
        vs = spec_variables(args.unit)
        ins = args.inputs.split(",") if args.inputs else [n for n, v in vs.items() if v.causality == "input"]
        outs = args.outputs.split(",") if args.outputs else [n for n, v in vs.items() if v.causality == "output"]
        for n in ins + outs:
            if n not in vs:
                raise UserError(f"unit '{args.unit}' has no variable '{n}'")
        safe = SAFE_INPUTS.get(args.unit, {})
        cmap = ChannelMap(args.unit, [Channel(n, vs[n].unit, safe.get(n, 0.0)) for n in ins],
                          [Channel(n, vs[n].unit) for n in outs])
        u = HardwareUnit(args.unit, args.url, cmap, variables=vs, hello_timeout_s=args.timeout, hold_steps=args.count,
                         deadline_s=args.deadline, key=read_key(args.key_file))
        h = to_ns(args.step)
        try:
            u.setup({}, 0, None)
            u.bind(cmap.input_names, cmap.output_names)
            u.set_inputs(cmap.safe_values)
            u.exit_initialization()
            pacer = Pacer(gc_off=False)
            pacer.start(0)
            for k in range(args.count):
                pacer.wait(k * h)
                u.step(k * h, h)
            pacer.stop()
        except UnitError as e:
            raise UserError(str(e)) from None
        finally:
            u.free()
        pr = u.provenance()
        print(f"rig: {pr['rig'].get('rig', '?')} (watchdog {pr['rig'].get('watchdog_s')} s)")
        r = pr["rtt_s"]
        if r["p50"] is not None:
            print(f"round trip: p50 {r['p50'] * 1e3:.3f} ms, p99 {r['p99'] * 1e3:.3f} ms, max {r['max'] * 1e3:.3f} ms")
        print("frames: " + ", ".join(f"{k} {v}" for k, v in pr["frames"].items()))
        if pr["frames"]["missed"]:
            print(f"rig-ping: {pr['frames']['missed']} of {args.count} round trips missed their deadline",
                  file=sys.stderr)
        print("last reading: " + ", ".join(f"{n} = {v:.6g}" for n, v in zip(cmap.output_names, u.get_outputs())))
        return 0

    return run
