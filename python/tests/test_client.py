"""ArmClient through the real processes: plant-sim, trajectory-gen and
controller-daemon, started here as the launcher starts them (one namespace
per test, realtime, until stopped, tick 0 half a second after the spawn).

Each test checks what a request did, not only its answer: after a swap the
status names the new law, the telemetry's controller field changes and a
``swap`` event arrives; a set shows as a ``param_changed`` event with the
old and new value; a refused request changes nothing.

Every process started is stopped in the fixture (SIGTERM, SIGKILL after 5 s)
and dies with this process if it is killed (PR_SET_PDEATHSIG); every wait
is bounded and sleeps.
"""

import ctypes
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

from arm_control import ArmClient, NoSystem, Rejected, messages

_PR_SET_PDEATHSIG = 1


def _die_with_parent():
    # Runs in the child before exec: if pytest is killed, its system is too.
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


class System:
    """The three processes of one namespace."""

    def __init__(self, bin_dir: Path, namespace: str, controller: str):
        self.namespace = namespace
        self.dir = Path(tempfile.mkdtemp(prefix=f"arm-pytest-{namespace}-"))
        start_at = time.monotonic_ns() + 500_000_000  # CLOCK_MONOTONIC, as the processes read it
        common = ["--namespace", namespace, "--mode", "realtime", "--duration", "0",
                  "--start-at-ns", str(start_at)]
        extra = {"controller-daemon": ["--controller", controller]}
        self.procs = []
        try:
            # the launcher's order: the setpoints first, the plant last
            for name in ("trajectory-gen", "controller-daemon", "plant-sim"):
                log = open(self.dir / f"{name}.log", "wb")
                p = subprocess.Popen(
                    [str(bin_dir / name), *common, *extra.get(name, [])],
                    stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                    preexec_fn=_die_with_parent,
                )
                log.close()
                self.procs.append((name, p))
        except BaseException:
            self.stop()
            raise

    def logs(self) -> str:
        out = []
        for name, _ in self.procs:
            try:
                text = (self.dir / f"{name}.log").read_text(errors="replace")
            except OSError:
                text = ""
            out.append(f"--- {name}\n{text[-3000:]}")
        return "\n".join(out)

    def alive(self) -> bool:
        return all(p.poll() is None for _, p in self.procs)

    def stop(self, grace: float = 5.0) -> None:
        for _, p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        for _, p in self.procs:
            try:
                p.wait(timeout=max(deadline - time.monotonic(), 0.01))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


@pytest.fixture
def system(request, bin_dir):
    """A running system in a namespace of this test, stopped afterwards."""
    controller = getattr(request, "param", "ct-nominal")
    ns = f"py-{request.node.name.replace('[', '-').rstrip(']')[:40]}-{os.getpid()}"
    sys_ = System(bin_dir, ns, controller)
    try:
        yield sys_
    finally:
        sys_.stop()
        rep = getattr(request.node, "rep_call", None)
        if rep is not None and rep.failed:
            print(sys_.logs())  # shown with the failure


@pytest.fixture
def arm(system):
    """A client of the test's system, once its loop runs (tick > 100)."""
    with ArmClient(system.namespace, timeout=10.0) as c:
        deadline = time.monotonic() + 20
        while True:
            assert system.alive(), f"a process ended early:\n{system.logs()}"
            try:
                if c.status()["tick"] > 100:
                    break
            except NoSystem:
                pass
            assert time.monotonic() < deadline, f"the daemon does not tick:\n{system.logs()}"
            time.sleep(0.05)
        yield c


def _until(f, timeout: float, what: str):
    """Polls ``f`` (every 20 ms, at most ``timeout`` s) until it returns a truthy value."""
    deadline = time.monotonic() + timeout
    while True:
        v = f()
        if v:
            return v
        assert time.monotonic() < deadline, f"{what}: not within {timeout} s"
        time.sleep(0.02)


def test_status_list_and_telemetry_describe_the_running_system(system, arm):
    s = arm.status()
    assert s["controller"] == "ct-nominal"
    assert s["safe_state"] is None
    laws = {l["name"]: l for l in arm.list()["laws"]}
    assert {"pd", "ct-nominal", "nn-feedforward"} <= set(laws)
    assert laws["nn-feedforward"]["params"]["eta"]["value"] == "0.15"

    tel = arm.telemetry()
    rec = tel.latest(timeout=5)
    assert rec is not None, f"no telemetry:\n{system.logs()}"
    assert str(rec.controller) == "ct-nominal"
    assert rec.safe_state == 0
    later = _until(lambda: (r := tel.latest(timeout=1)) and r.tick > rec.tick and r, 5, "a newer tick")
    assert later.t > rec.t
    # every tick between two reads, with a buffer
    many = arm.telemetry(buffer=512)
    recs = list(many.iter(idle_timeout=2, duration=0.3))
    assert len(recs) > 50, len(recs)
    ticks = [r.tick for r in recs]
    assert ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
    d = messages.as_dict(recs[-1])
    assert d["controller"] == "ct-nominal" and d["safe_state_name"] == "running"
    assert len(d["e"]) == 2

    st = arm.stats().latest(timeout=3)
    assert st is not None and str(st.controller) == "ct-nominal"


def test_swap_to_pd_and_back_set_and_reset_take_effect(system, arm):
    events = arm.events()
    tel = arm.telemetry()

    a = arm.swap("pd")
    assert a.ok and a.tick > 0, a
    _until(lambda: arm.status()["controller"] == "pd", 5, "status naming pd")
    rec = tel.wait_for(lambda r: str(r.controller) == "pd", timeout=5)
    assert rec is not None, "telemetry's controller never became pd"
    ev = events.wait_for(
        lambda e: e.kind == messages.EventKind.SWAP_APPLIED and str(e.law) == "pd", timeout=5
    )
    assert ev is not None, "no swap event"
    assert str(ev.other) == "ct-nominal"
    assert ev.key_str() == "requested"

    # a learning law with an override, then a set of one of its parameters
    a = arm.swap("nn-feedforward", {"eta": 0.1}, blend_ticks=20)
    assert a.ok, a
    _until(lambda: arm.status()["controller"] == "nn-feedforward", 5, "status naming nn-feedforward")
    a = arm.set({"eta": 0.05})
    assert a.ok, a
    ev = events.wait_for(
        lambda e: e.kind == messages.EventKind.PARAM_CHANGED and e.key_str() == "eta", timeout=5
    )
    assert ev is not None, "no param_changed event for eta"
    assert (ev.old, ev.new) == (0.1, 0.05)
    assert arm.status()["controller"] == "nn-feedforward"  # a set keeps the law

    # reset with nothing latched: answered, and the loop says so
    a = arm.reset(check=False)
    ev = events.wait_for(lambda e: e.kind == messages.EventKind.RESET, timeout=5)
    assert ev is not None, f"no reset event (answer {a})"
    assert ev.key_str() == "nothing_latched", ev.key_str()

    a = arm.swap("ct-nominal")
    assert a.ok, a
    _until(lambda: arm.status()["controller"] == "ct-nominal", 5, "status naming ct-nominal again")
    assert tel.wait_for(lambda r: str(r.controller) == "ct-nominal", timeout=5) is not None
    swaps = arm.status()["swaps"]
    assert len(swaps) >= 3, swaps


def test_refused_requests_change_nothing_and_name_the_cause(system, arm):
    before = arm.status()
    with pytest.raises(Rejected, match="no-such-law"):
        arm.swap("no-such-law")
    with pytest.raises(Rejected, match="kp"):
        arm.swap("pd", {"kp": 1.0})  # pd has no parameter kp
    a = arm.swap("nn-feedforward", {"eta": -1.0}, check=False)
    assert not a.ok and "eta" in a.text, a
    after = arm.status()
    assert after["controller"] == before["controller"] == "ct-nominal"
    assert len(after["swaps"]) == len(before["swaps"])
    assert after["rejected_requests"] >= before["rejected_requests"] + 3


def test_no_daemon_is_named_by_namespace_and_service(bin_dir):
    ns = f"py-nobody-{os.getpid()}"
    t0 = time.monotonic()
    with ArmClient(ns, timeout=0.3) as c:
        with pytest.raises(NoSystem) as e:
            c.status()
    assert time.monotonic() - t0 < 5
    msg = str(e.value)
    assert f"no controller daemon in namespace {ns}" in msg, msg
    assert f"arm/{ns}/control does not exist" in msg, msg


def test_a_killed_daemon_is_noticed_not_waited_for(system, arm):
    daemon = dict(system.procs)["controller-daemon"]
    daemon.send_signal(signal.SIGKILL)
    daemon.wait(timeout=5)
    t0 = time.monotonic()
    with pytest.raises(NoSystem) as e:
        arm.status()  # timeout 10 s: the death is seen long before
    took = time.monotonic() - t0
    assert took < 3, f"{took:.1f} s to notice a dead daemon"
    msg = str(e.value)
    assert system.namespace in msg, msg
    assert "went away" in msg or "no controller daemon is running" in msg, msg


def test_root_prefix_and_domain_follow_ipc_types_root(monkeypatch):
    from arm_control import RootError, config

    uid = os.geteuid()
    monkeypatch.delenv("ARM_IOX_DOMAIN", raising=False)
    assert (config.iox_root(), config.iox_prefix()) == (f"/dev/shm/iceoryx2-{uid}/", f"iox2_{uid}_")
    monkeypatch.setenv("ARM_IOX_DOMAIN", "")
    assert config.domain() is None
    monkeypatch.setenv("ARM_IOX_DOMAIN", "lab-1_a")
    assert (config.iox_root(), config.iox_prefix()) == (
        f"/dev/shm/iceoryx2-{uid}-lab-1_a/",
        f"iox2_{uid}_lab-1_a_",
    )
    for bad in ["../x", "a/b", "a b", "x" * 33, "é", "a.b"]:
        monkeypatch.setenv("ARM_IOX_DOMAIN", bad)
        with pytest.raises(RootError) as e:
            config.domain()
        assert "ARM_IOX_DOMAIN" in str(e.value) and repr(bad) in str(e.value)
        # as root.rs: the default here, refused before a node is made
        assert config.iox_root() == f"/dev/shm/iceoryx2-{uid}/"
        with pytest.raises(RootError):
            config.create_node("never")
    assert config.service_name("lab.1", "control") == "arm/lab.1/control"
    for bad in ["", "a/b", "x" * 65, "ns é"]:
        with pytest.raises(config.ArmError, match="namespace"):
            config.service_name(bad, "control")


def test_a_service_made_with_other_settings_or_types_is_refused_by_name():
    # Made here the way another build or tool could have made them.
    import ctypes

    import iceoryx2 as iox2

    from arm_control import OpenError, config

    ns = f"py-foreign-{os.getpid()}"
    node = config.create_node("foreign")
    few = (
        node.service_builder(iox2.ServiceName.new(config.service_name(ns, config.TELEMETRY)))
        .publish_subscribe(messages.LoopTelemetry)
        .max_subscribers(1)
        .create()
    )
    other = (
        node.service_builder(iox2.ServiceName.new(config.service_name(ns, config.STATS)))
        .publish_subscribe(ctypes.c_uint64)
        .create()
    )
    try:
        with pytest.raises(OpenError) as e:
            config.open_telemetry(node, ns)
        assert e.value.reason == "DoesNotSupportRequestedAmountOfSubscribers"
        assert f"arm/{ns}/telemetry" in str(e.value) and "other settings" in str(e.value)
        with pytest.raises(OpenError) as e:
            config.open_stats(node, ns)
        assert f"arm/{ns}/stats" in str(e.value) and "incompatible message layout" in str(e.value)
    finally:
        # services and nodes have no delete(): they go with their last reference
        del few, other, node
