"""Serves a Python control law to the controller daemon's ``external`` law.

    python -m arm_control.run_law python/examples/pd.py --namespace default
    armctl swap external --set budget_us=300     # the daemon now asks this process
    armctl swap pd                               # and no longer

Per tick the daemon publishes the input (``external/input``) and notifies;
this process wakes, runs ``update`` and publishes the torque for that tick
(``external/output``) with a notify. An answer later than the daemon's
budget is dropped there: the fallback answered that tick. The process never
talks to the plant, and the daemon's limiter bounds whatever it sends.

One law process per namespace: it holds the answer topic's only publisher,
so a second one is refused naming the namespace. It may start before the
daemon (which can then start with ``--controller external``): whichever
comes first creates the external law's services, with the same settings.
It serves until SIGINT/SIGTERM (or ``--duration``) and then leaves cleanly.
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import importlib.util
import inspect
import json
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Deque, Dict, List, Optional, Type

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - older Pythons
    import tomli as tomllib  # type: ignore[no-redef]

import numpy as np

from . import config as cfg
from . import messages as m
from .config import ArmError
from .law import Law, LawContext, LawInput
from .model import PaperArm

# How often a blocking wait looks at the stop flag.
_STOP_POLL_S = 0.05
# Update times kept for --stats-json (the newest; 10 min at 1 kHz).
_UPDATE_SAMPLES = 600_000
# How often the process looks for its daemon: once the daemon it served has
# gone, the process ends, so that it does not hold the namespace's services.
_DAEMON_POLL_S = 1.0


class AlreadyServed(ArmError):
    """Another law process serves the namespace."""


def load_law(path: str, class_name: Optional[str] = None) -> Law:
    """The law defined in the Python file ``path``: the class ``class_name``,
    or the only subclass of ``Law`` the file defines."""
    p = Path(path)
    if not p.is_file():
        raise ArmError(f"law file {path}: not a file")
    spec = importlib.util.spec_from_file_location(f"arm_control_law_{p.stem}", p)
    if spec is None or spec.loader is None:
        raise ArmError(f"law file {path}: cannot be imported as Python")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    found: List[Type[Law]] = [
        c
        for _, c in inspect.getmembers(module, inspect.isclass)
        if issubclass(c, Law) and c is not Law and c.__module__ == module.__name__
    ]
    if class_name is not None:
        found = [c for c in found if c.__name__ == class_name]
        if not found:
            raise ArmError(f"law file {path}: no Law subclass named {class_name!r}")
    if len(found) != 1:
        names = ", ".join(c.__name__ for c in found) or "none"
        raise ArmError(f"law file {path}: want exactly one Law subclass (found {names}); pick one with --class")
    return found[0]()


class Stats:
    """What the process did, for its exit line and ``--stats-json``."""

    def __init__(self) -> None:
        self.answered = 0
        self.activations = 0
        self.errors = 0
        # the newest updates only: a law process serves for hours, and one
        # number per tick would grow without bound
        self.update_ns: Deque[int] = collections.deque(maxlen=_UPDATE_SAMPLES)

    def as_dict(self) -> Dict[str, Any]:
        u = sorted(self.update_ns)

        def pct(q: float) -> Optional[int]:
            return u[min(len(u) - 1, int(q * len(u)))] if u else None

        return {
            "answered": self.answered,
            "activations": self.activations,
            "errors": self.errors,
            "python": sys.version.split()[0],
            "update_ns": {"count": len(u), "p50": pct(0.5), "p99": pct(0.99), "max": u[-1] if u else None},
        }


class LawServer:
    """The law process's ports in one namespace, and its loop."""

    def __init__(self, law: Law, namespace: str, spin: bool = False):
        self.law = law
        self.namespace = cfg.check_namespace(namespace)
        self.spin = spin
        self.node = cfg.create_node("arm-control-law")
        # Opened or created with the daemon's own settings: whichever of the
        # daemon and this process comes first creates them, so a law process
        # can be up before a daemon that starts with it.
        inp = cfg.open_pubsub(self.node, namespace, cfg.EXTERNAL_INPUT, create=True)
        out = cfg.open_pubsub(self.node, namespace, cfg.EXTERNAL_OUTPUT, create=True)
        # The claim first: the answer topic admits one publisher.
        try:
            self.publisher = out.publisher_builder().create()
        except Exception as e:
            raise AlreadyServed(
                f"another law process serves namespace {namespace}: the answer topic "
                f"{cfg.service_name(namespace, cfg.EXTERNAL_OUTPUT)} admits one publisher "
                f"({cfg._reason(e)}); stop it first"
            ) from None
        self.subscriber = inp.subscriber_builder().buffer_size(1).create()
        self.listener = None
        if not spin:
            ev = cfg.open_event(self.node, namespace, cfg.EXTERNAL_INPUT, create=True)
            self.listener = ev.listener_builder().create()
        ev = cfg.open_event(self.node, namespace, cfg.EXTERNAL_OUTPUT, create=True)
        self.notifier = ev.notifier_builder().create()
        self.stats = Stats()
        self._configured_with: Optional[bytes] = None
        self._active = False
        self._failed = False
        self.stop = False
        self.daemon_seen = False
        self.daemon_gone = False
        self._next_daemon_check = 0.0

    def _look_for_daemon(self) -> None:
        """Ends the serving once a daemon was there and is gone (its control
        service no longer exists)."""
        now = time.monotonic()
        if now < self._next_daemon_check:
            return
        self._next_daemon_check = now + _DAEMON_POLL_S
        try:
            svc = cfg.open_control(self.node, self.namespace)
            del svc
            self.daemon_seen = True
        except cfg.NoSystem:
            if self.daemon_seen:
                self.daemon_gone = True
                self.stop = True
        except ArmError:
            pass

    def _configure(self, msg: Any) -> None:
        text = bytes(msg.params[: msg.params_len]) + bytes(msg.nominal) + bytes(msg.kp) + bytes(msg.kv)
        if text == self._configured_with:
            return
        params = tomllib.loads(bytes(msg.params[: msg.params_len]).decode("utf-8"))
        ctx = LawContext(
            model=PaperArm.from_numbers(list(msg.nominal)),
            kp=np.array(msg.kp),
            kv=np.array(msg.kv),
            dt=msg.dt,
        )
        self.law.configure(params, ctx)
        self._configured_with = text

    def _answer(self, msg: Any) -> m.ExternalOutput:
        """The law's answer to one input; any exception is the law's failure,
        reported to the daemon (status LAW_ERROR) and logged once."""
        out = m.ExternalOutput(tick=msg.tick, status=m.EXTERNAL_OK)
        try:
            activate = bool(msg.flags & m.EXTERNAL_ACTIVATE) or not self._active
            if activate:
                self._failed = False
                self._configure(msg)
            if self._failed:
                raise RuntimeError("failed before; waiting for the next activation")
            x = LawInput(msg)
            if activate:
                self.law.activate(x)
                self._active = True
                self.stats.activations += 1
            t0 = time.perf_counter_ns()
            tau = np.asarray(self.law.update(x), dtype=float).reshape(2)
            self.stats.update_ns.append(time.perf_counter_ns() - t0)
            out.tau[0], out.tau[1] = float(tau[0]), float(tau[1])
        except Exception:
            if not self._failed:
                print(f"run_law: {self.law.name} failed at tick {msg.tick}:", file=sys.stderr)
                traceback.print_exc()
            self._failed = True
            self.stats.errors += 1
            out.status = m.EXTERNAL_LAW_ERROR
        return out

    def serve_one(self) -> bool:
        """Answers the newest input, if there is one; false if none."""
        sample = self.subscriber.receive()
        if sample is None:
            return False
        msg = m.ExternalInput.from_buffer_copy(ctypes.string_at(sample.payload_ptr, ctypes.sizeof(m.ExternalInput)))
        del sample
        if msg.flags & m.EXTERNAL_CONFIGURE:
            # The daemon builds `external`: configure now and acknowledge
            # (status LAW_ERROR refuses the swap); the swap's tick then only
            # activates, and every connection is made.
            ack = m.ExternalOutput(tick=msg.tick, status=m.EXTERNAL_OK)
            try:
                self._configured_with = None
                self._configure(msg)
                self._failed = False
                # One dry run before the acknowledgement, its torque thrown
                # away: the first answer that counts (the swap's tick) would
                # otherwise pay for cold code and caches after an idle spell
                # (measured: late in 3 of 6 swaps). The swap's tick
                # activates the law again, from its own measurement.
                x = LawInput(msg)
                self.law.activate(x)
                self.law.update(x)
            except Exception:
                print(f"run_law: {self.law.name} refused its configuration:", file=sys.stderr)
                traceback.print_exc()
                self._configured_with = None
                ack.status = m.EXTERNAL_LAW_ERROR
            self._active = False
            self.publisher.send_copy(ack)
            self.notifier.notify()
            return True
        self.publisher.send_copy(self._answer(msg))
        self.notifier.notify()
        self.stats.answered += 1
        return True

    def run(self, duration: Optional[float] = None) -> None:
        end = None if duration is None else time.monotonic() + duration
        timeout = cfg.iox2.Duration.from_secs_f64(_STOP_POLL_S)
        while not self.stop and (end is None or time.monotonic() < end):
            self._look_for_daemon()
            if self.spin:
                # the whole core, on purpose (bench: --wait spin)
                self.serve_one()
                continue
            try:
                self.listener.timed_wait(timeout)
            except Exception:
                # a signal inside the wait (InterruptSignal): look at the flag
                continue
            while self.serve_one():
                pass


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m arm_control.run_law",
        description=(
            "Serve a Python control law to the controller daemon's `external` law: each tick the "
            "daemon sends this process the measurement and setpoint, and takes its torque back "
            "within budget_us (else its fallback answers that tick). Then `armctl swap external`."
        ),
    )
    ap.add_argument("law", help="Python file that defines one subclass of arm_control.law.Law")
    ap.add_argument("--class", dest="class_name", help="which Law subclass of the file (if it has several)")
    ap.add_argument("--namespace", default="default", help="the system's namespace (default: default)")
    ap.add_argument(
        "--wait",
        choices=("blocking", "spin"),
        default="blocking",
        help="blocking: sleep on the input's event (default); spin: poll without sleeping (a whole core)",
    )
    ap.add_argument("--duration", type=float, metavar="S", help="stop after this long")
    ap.add_argument("--stats-json", metavar="PATH", help="write what the process did here at exit (JSON)")
    a = ap.parse_args(argv)
    try:
        law = load_law(a.law, a.class_name)
        server = LawServer(law, a.namespace, spin=a.wait == "spin")
    except ArmError as e:
        print(f"run_law: {e}", file=sys.stderr)
        return 2

    def on_signal(signum, _frame):
        server.stop = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    print(
        f"run_law: serving {law.name} ({a.law}) in namespace {a.namespace}, {a.wait} wait, "
        f"Python {sys.version.split()[0]}; now `armctl swap external`",
        flush=True,
    )
    server.run(a.duration)
    s = server.stats.as_dict()
    why = f"the daemon of namespace {a.namespace} has stopped" if server.daemon_gone else "stopped"
    print(
        f"run_law: {why}: {s['answered']} ticks answered, {s['activations']} activations, {s['errors']} errors",
        flush=True,
    )
    if a.stats_json:
        Path(a.stats_json).write_text(json.dumps(s, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
