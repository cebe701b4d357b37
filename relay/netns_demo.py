"""``make relay-demo``: the robot / ground-station split on two Linux network namespaces (root only).

Builds two namespaces joined by a veth pair (10.77.0.1 robot, 10.77.0.2 ground), each with its
host-only bus (``ttl=0``, multicast routed to ``lo``) and a LAN bus (``ttl=1``, a /24 of
multicast groups routed to the veth), starts a relay end in each with a fresh key, and checks:

1. a task command published on the ground's bus arrives on the robot's bus (signed and verified);
2. a controller status published on the robot's bus arrives on the ground's bus;
3. the robot's own loop (``G1_STATE``, ``ttl=0``) is not heard in the ground namespace;
4. an unsigned task command multicast on the LAN from the ground namespace is dropped and counted;
5. a hand-made LCM datagram sent from the ground namespace to the robot's address and bus port,
   and one multicast to the robot bus's group out of the ground's LAN card, are not heard on the
   robot's bus (LCM binds the group address, and the group is joined on ``lo`` only); as a
   control, the same datagram multicast to the LAN bus's group is heard on the LAN bus.

    python -m relay.netns_demo [--keep]      # exit 0 when every check holds
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from relay.keys import generate_key_file

__all__ = ["DemoResult", "netns_available", "run_demo"]

ROOT = Path(__file__).resolve().parent.parent
ROBOT_IP, GROUND_IP = "10.77.0.1", "10.77.0.2"
LAN_GROUP_NET = "239.255.77.0/24"


def netns_available() -> str:
    """Why the demo cannot run here ('' when it can)."""
    if os.geteuid() != 0:
        return "needs root (ip netns, veth)"
    if shutil.which("ip") is None:
        return "needs the `ip` tool (Debian iproute2)"
    probe = f"hvlm-probe{os.getpid()}"
    res = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        return f"`ip netns add` failed: {res.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True, check=False)
    return ""


@dataclass
class DemoResult:
    """Each check's verdict and the relay ends' last counter lines."""

    checks: dict[str, bool] = field(default_factory=dict)
    robot_status: str = ""
    ground_status: str = ""
    log: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(self.checks.values())


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


def _in(ns: str, *argv: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", HVLM_LCM_ROUTE="skip")
    return subprocess.run(["ip", "netns", "exec", ns, *argv], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)


def _spawn(ns: str, *argv: str, out: Path) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", HVLM_LCM_ROUTE="skip")
    fh = out.open("wb")
    return subprocess.Popen(["ip", "netns", "exec", ns, *argv], cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT)


def _listen_while(ns: str, url: str, channels: str, action: list[tuple[str, list[str]]], *, seconds: float,
                  tmp: Path) -> str:
    """Listen in ``ns`` while the ``action`` commands run (each in its namespace); the listener's output."""
    py = sys.executable
    out = tmp / f"listen-{time.monotonic_ns()}.txt"
    lis = _spawn(ns, py, "-m", "relay.probe", "listen", "--url", url, "--channels", channels, "--seconds", str(seconds),
                 out=out)
    deadline = time.monotonic() + 15
    while "LISTENING" not in out.read_text(errors="replace") and time.monotonic() < deadline:
        time.sleep(0.05)
    for act_ns, argv in action:
        _in(act_ns, py, *argv)
    lis.wait(seconds + 20)
    return out.read_text(errors="replace")


def run_demo(*, port: int = 7667, lan_port: int = 7668, keep: bool = False) -> DemoResult:
    """Build the namespaces, run the checks, tear everything down (unless ``keep``)."""
    res = DemoResult()
    tag = str(os.getpid())[-6:]
    ns_r, ns_g = f"hvlm-r{tag}", f"hvlm-g{tag}"
    ve_r, ve_g = f"hvr{tag}", f"hvg{tag}"
    net = _Net(ns_r=ns_r, ns_g=ns_g, local=f"udpm://239.255.76.67:{port}?ttl=0", lan=f"udpm://239.255.77.1:{lan_port}?ttl=1",
               port=port, lan_port=lan_port)
    procs: list[subprocess.Popen[bytes]] = []
    tmp = Path(tempfile.mkdtemp(prefix="hvlm-relay-demo-"))
    try:
        _make_namespaces(ns_r, ns_g, ve_r, ve_g)
        logs = _start_relays(procs, net, tmp)
        res.log.append(f"namespaces {ns_r} ({ROBOT_IP}) and {ns_g} ({GROUND_IP}), veth {ve_r}<->{ve_g}; "
                       f"host-only bus {net.local}, LAN bus {net.lan}")
        _run_checks(res, net, logs["robot"], tmp)
    finally:
        _tear_down(procs, res, tmp, (ns_r, ns_g), keep)
    return res


def _make_namespaces(ns_r: str, ns_g: str, ve_r: str, ve_g: str) -> None:
    """Two namespaces joined by a veth pair; in each, the host-only bus on lo and the LAN bus on the veth."""
    _ip("netns", "add", ns_r)
    _ip("netns", "add", ns_g)
    _ip("link", "add", ve_r, "type", "veth", "peer", "name", ve_g)
    _ip("link", "set", ve_r, "netns", ns_r)
    _ip("link", "set", ve_g, "netns", ns_g)
    for ns, dev, addr in ((ns_r, ve_r, ROBOT_IP), (ns_g, ve_g, GROUND_IP)):
        _ip("-n", ns, "link", "set", "lo", "up")
        _ip("-n", ns, "link", "set", "lo", "multicast", "on")
        _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
        _ip("-n", ns, "link", "set", dev, "up")
        _ip("-n", ns, "link", "set", dev, "multicast", "on")
        _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "lo")  # the host-only bus
        _ip("-n", ns, "route", "add", LAN_GROUP_NET, "dev", dev)  # the LAN bus (longest prefix wins)


@dataclass(frozen=True)
class _Net:
    """The two namespaces and the two buses' URLs and ports."""

    ns_r: str
    ns_g: str
    local: str
    lan: str
    port: int
    lan_port: int


def _start_relays(procs: list[subprocess.Popen[bytes]], net: _Net, tmp: Path) -> dict[str, Path]:
    """One relay end per namespace (appended to ``procs``), waited for until ready; their log files."""
    key = tmp / "relay.key"
    generate_key_file(key)
    logs = {"robot": tmp / "relay-robot.txt", "ground": tmp / "relay-ground.txt"}
    for end, ns in (("robot", net.ns_r), ("ground", net.ns_g)):
        procs.append(_spawn(ns, sys.executable, "-m", "relay", "run", "--end", end, "--local", net.local, "--lan", net.lan,
                            "--key", str(key), "--status-every", "1", out=logs[end]))
    deadline = time.monotonic() + 30
    while not all("ready:" in p.read_text(errors="replace") for p in logs.values()) and time.monotonic() < deadline:
        time.sleep(0.1)
    return logs


def _send(url: str, channel: str, count: int = 1) -> list[str]:
    return ["-m", "relay.probe", "send", "--url", url, "--channel", channel, "--count", str(count)]


def _run_checks(res: DemoResult, net: _Net, robot_log: Path, tmp: Path) -> None:
    """The demo's checks, each a listener in one namespace while probes run in the other; into ``res.checks``."""
    ns_r, ns_g, local, lan, port, lan_port = net.ns_r, net.ns_g, net.local, net.lan, net.port, net.lan_port
    got = _listen_while(ns_r, local, "TASK_COMMAND", [(ns_g, _send(local, "TASK_COMMAND"))], seconds=2.0, tmp=tmp)
    res.checks["task command ground -> robot through the relay"] = "RX TASK_COMMAND" in got
    got = _listen_while(ns_g, local, "CONTROLLER_STATUS", [(ns_r, _send(local, "CONTROLLER_STATUS"))], seconds=2.0, tmp=tmp)
    res.checks["controller status robot -> ground through the relay"] = "RX CONTROLLER_STATUS" in got
    got = _listen_while(ns_g, local, "G1_STATE", [(ns_r, _send(local, "G1_STATE", 5))], seconds=2.0, tmp=tmp)
    res.checks["robot's own bus (G1_STATE, ttl=0) not heard on the ground"] = "DONE 0" in got
    got = _listen_while(ns_r, local, "TASK_COMMAND", [(ns_g, _send(lan, "TASK_COMMAND", 3))], seconds=2.0, tmp=tmp)
    time.sleep(1.5)  # one status period
    robot_text = robot_log.read_text(errors="replace")
    res.checks["unsigned task command on the LAN dropped and counted"] = "DONE 0" in got and "unsigned=3" in robot_text
    got = _listen_while(ns_r, local, "TASK_COMMAND", [
        (ns_g, ["-m", "relay.probe", "raw", "--host", ROBOT_IP, "--port", str(port), "--channel", "TASK_COMMAND"]),
        (ns_g, ["-m", "relay.probe", "raw", "--host", "239.255.76.67", "--port", str(port), "--via", GROUND_IP,
                "--channel", "TASK_COMMAND"])], seconds=2.0, tmp=tmp)
    res.checks["raw LCM datagrams from the LAN (unicast to the port, multicast to the group) not heard"] = "DONE 0" in got
    # control: the same hand-made datagram multicast to the LAN bus's group is heard there
    got = _listen_while(ns_r, lan, "TASK_COMMAND", [
        (ns_g, ["-m", "relay.probe", "raw", "--host", "239.255.77.1", "--port", str(lan_port), "--via", GROUND_IP,
                "--channel", "TASK_COMMAND"])], seconds=2.0, tmp=tmp)
    res.checks["control: the same raw datagram to the LAN bus's group is heard on the LAN bus"] = "RX TASK_COMMAND" in got


def _tear_down(procs: list[subprocess.Popen[bytes]], res: DemoResult, tmp: Path, namespaces: tuple[str, str],
               keep: bool) -> None:
    """Stop the relays, keep each end's last drop counters in ``res``, delete namespaces and logs unless ``keep``."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(2)
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
    for end, attr in (("robot", "robot_status"), ("ground", "ground_status")):
        f = tmp / f"relay-{end}.txt"
        lines = [x for x in f.read_text(errors="replace").splitlines() if " dropped " in x] if f.exists() else []
        setattr(res, attr, lines[-1] if lines else "")
    if not keep:
        for ns in namespaces:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m relay.netns_demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--port", type=int, default=7667, help="host-only bus port in both namespaces (fresh ones: no clash)")
    parser.add_argument("--lan-port", type=int, default=7668)
    parser.add_argument("--keep", action="store_true", help="leave the namespaces and logs for inspection")
    args = parser.parse_args(argv)
    why = netns_available()
    if why:
        print(f"relay-demo: cannot run: {why}", file=sys.stderr)
        return 2
    res = run_demo(port=args.port, lan_port=args.lan_port, keep=args.keep)
    for line in res.log:
        print(line)
    for name, ok in res.checks.items():
        print(f"  {'PASS' if ok else 'FAIL'}  {name}")
    print(res.robot_status)
    print(res.ground_status)
    return 0 if res.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
